#include "map/io/json_fields.h"

#include <cmath>
#include <stdexcept>
#include <utility>

namespace camreloc::io_internal {

FieldSource::FieldSource(std::string name, FieldError error)
    : name(std::move(name)), error(error) {}

void FieldSource::Fail(const std::string& field, const std::string& what) const {
  const std::string message = name + ": " + field + ": " + what;
  if (error == FieldError::kInvalidArgument) throw std::invalid_argument(message);
  throw std::runtime_error(message);
}

std::string FieldName(const std::string& path, const std::string& key) {
  return path.empty() ? key : path + "." + key;
}

// ---------------------------------------------------------------- data-file values

const Json& Member(const Json& j, const std::string& key, const FieldSource& source,
                   const std::string& path) {
  if (!j.is_object() || !j.contains(key)) source.Fail(FieldName(path, key), "missing");
  return j.at(key);
}

double Number(const Json& j, const FieldSource& source, const std::string& field) {
  if (!j.is_number()) source.Fail(field, "expected a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) source.Fail(field, "non-finite value");
  return v;
}

double NumberOrNan(const Json& j, const FieldSource& source, const std::string& field) {
  if (j.is_null()) source.Fail(field, "non-finite value (null)");
  return Number(j, source, field);
}

std::vector<double> Numbers(const Json& j, const FieldSource& source, const std::string& field) {
  std::vector<double> out;
  if (!j.is_array()) source.Fail(field, "expected an array");
  for (std::size_t i = 0; i < j.size(); ++i) {
    const std::string element = field + "[" + std::to_string(i) + "]";
    if (j[i].is_array()) {
      const auto row = Numbers(j[i], source, element);
      out.insert(out.end(), row.begin(), row.end());
    } else {
      out.push_back(Number(j[i], source, element));
    }
  }
  return out;
}

Eigen::Matrix4d Matrix4FromRows(const Json& j, const FieldSource& source,
                                const std::string& field) {
  const std::string shape_error = "expected 4x4 matrix (4 rows of 4 numbers)";
  if (!j.is_array() || j.size() != 4) source.Fail(field, shape_error);
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    if (!j[r].is_array() || j[r].size() != 4) source.Fail(field, shape_error);
    for (int c = 0; c < 4; ++c) M(r, c) = NumberOrNan(j[r][c], source, field);
  }
  return M;
}

Eigen::Matrix3d Matrix3FromNumbers(const Json& j, const FieldSource& source,
                                   const std::string& field) {
  const std::vector<double> v = Numbers(j, source, field);
  if (v.size() != 9) source.Fail(field, "expected 3x3 matrix (9 numbers)");
  return Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(v.data());
}

Eigen::Matrix4d Matrix4FromNumbers(const Json& j, const FieldSource& source,
                                   const std::string& field) {
  const std::vector<double> v = Numbers(j, source, field);
  if (v.size() != 16) source.Fail(field, "expected 4x4 matrix (16 numbers)");
  return Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(v.data());
}

void ReadValue(const Json& j, const FieldSource& source, const std::string& field,
               std::string* value) {
  if (!j.is_string()) source.Fail(field, "expected a string");
  *value = j.get<std::string>();
}

void ReadValue(const Json& j, const FieldSource& source, const std::string& field, int* value) {
  if (!j.is_number_integer()) source.Fail(field, "expected an integer");
  *value = j.get<int>();
}

void ReadValue(const Json& j, const FieldSource& source, const std::string& field, double* value) {
  *value = NumberOrNan(j, source, field);
}

void ReadValue(const Json& j, const FieldSource& source, const std::string& field, float* value) {
  *value = static_cast<float>(NumberOrNan(j, source, field));
}

void ReadValue(const Json& j, const FieldSource& source, const std::string& field, bool* value) {
  if (!j.is_boolean()) source.Fail(field, "expected a boolean");
  *value = j.get<bool>();
}

void ReadValue(const Json& j, const FieldSource& source, const std::string& field,
               std::vector<double>* value) {
  *value = Numbers(j, source, field);
}

// ---------------------------------------------------------------- the keys of one object

JsonFields::JsonFields(const Json& j, std::string path, FieldSource source)
    : j_(j), path_(std::move(path)), source_(std::move(source)) {}

JsonFields JsonFields::Options(const Json& j, std::string path, const std::string& source) {
  JsonFields fields(j, std::move(path), {source, FieldError::kInvalidArgument});
  if (!j.is_object()) fields.Fail(fields.path_, "must be an object");
  return fields;
}

const Json& JsonFields::Member(const std::string& key) {
  used_.insert(key);
  return io_internal::Member(j_, key, source_, path_);
}

const Json* JsonFields::Sub(const std::string& key) {
  used_.insert(key);
  return j_.contains(key) ? &j_.at(key) : nullptr;
}

void JsonFields::Finish() const {
  for (const auto& [key, value] : j_.items()) {
    if (!used_.count(key)) Fail(Name(key), "unknown key");
  }
}

// ---------------------------------------------------------------- cameras and transforms

void ReadCameraIntrinsics(JsonFields& fields, CameraKeys keys, Camera* camera) {
  auto read = [&](const char* key, auto* value) {
    if (keys == CameraKeys::kRequired) {
      fields.Require(key, value);
    } else {
      fields.Get(key, value);
    }
  };
  std::string model = ToString(camera->model);
  read("model", &model);
  try {
    camera->model = CameraModelFromString(model);
  } catch (const std::invalid_argument& e) {
    fields.Fail(fields.Name("model"), e.what());
  }
  read("width", &camera->width);
  read("height", &camera->height);
  read("fx", &camera->fx);
  read("fy", &camera->fy);
  read("cx", &camera->cx);
  read("cy", &camera->cy);
  if (keys == CameraKeys::kRequired) {
    fields.ReadIfPresent("dist", &camera->dist);
  } else {
    fields.Get("dist", &camera->dist);
  }
}

Json CameraJson(const Camera& c) {
  return {{"model", ToString(c.model)},
          {"width", c.width},
          {"height", c.height},
          {"fx", c.fx},
          {"fy", c.fy},
          {"cx", c.cx},
          {"cy", c.cy},
          {"dist", c.dist}};
}

Json Matrix4RowsJson(const Eigen::Isometry3d& T) {
  Json rows = Json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({T(r, 0), T(r, 1), T(r, 2), T(r, 3)});
  return rows;
}

}  // namespace camreloc::io_internal
