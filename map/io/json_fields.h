// Private to camreloc (map/io and map/synthetic): the one reader of JSON fields. Every error names
// its document and field, "<source>: <field>: <what>", where <field> is the key path in the
// document ("frames[2].camera.fx", "lidar.num_beams"), and is thrown as the document's exception:
// std::runtime_error for data files, std::invalid_argument for option files.
#pragma once

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "map/camera.h"

namespace camreloc::io_internal {

using Json = nlohmann::json;

enum class FieldError { kRuntimeError, kInvalidArgument };

// The document a field is read from: `name` (a file path or the caller's label) starts every
// message. Implicit from a path, for data files.
struct FieldSource {
  FieldSource(std::string name, FieldError error = FieldError::kRuntimeError);  // NOLINT
  [[noreturn]] void Fail(const std::string& field, const std::string& what) const;

  std::string name;
  FieldError error;
};

// "path.key", or "key" at the root (path "").
std::string FieldName(const std::string& path, const std::string& key);

// ---------------------------------------------------------------- data-file values, checked
// strictly: a number must be a JSON number ("expected a number"), an int a JSON integer, ...

// j[key] of the object j at `path`; "<path.key>: missing" when j is not an object or lacks it.
const Json& Member(const Json& j, const std::string& key, const FieldSource& source,
                   const std::string& path);
double Number(const Json& j, const FieldSource& source, const std::string& field);
// As Number, but JSON null (NaN written by other tools) reads as "non-finite value (null)".
double NumberOrNan(const Json& j, const FieldSource& source, const std::string& field);
// Numbers of a flat array, or of a nested array of rows (flattened row-major).
std::vector<double> Numbers(const Json& j, const FieldSource& source, const std::string& field);
// A 4x4 matrix written as 4 rows of 4 numbers (NumberOrNan each).
Eigen::Matrix4d Matrix4FromRows(const Json& j, const FieldSource& source, const std::string& field);
// 9 / 16 Numbers, row-major (flat or as rows).
Eigen::Matrix3d Matrix3FromNumbers(const Json& j, const FieldSource& source,
                                   const std::string& field);
Eigen::Matrix4d Matrix4FromNumbers(const Json& j, const FieldSource& source,
                                   const std::string& field);

// One strictly checked value by type: string, integer, NumberOrNan (double, float), boolean,
// Numbers.
void ReadValue(const Json& j, const FieldSource& source, const std::string& field,
               std::string* value);
void ReadValue(const Json& j, const FieldSource& source, const std::string& field, int* value);
void ReadValue(const Json& j, const FieldSource& source, const std::string& field, double* value);
void ReadValue(const Json& j, const FieldSource& source, const std::string& field, float* value);
void ReadValue(const Json& j, const FieldSource& source, const std::string& field, bool* value);
void ReadValue(const Json& j, const FieldSource& source, const std::string& field,
               std::vector<double>* value);

// ---------------------------------------------------------------- the keys of one object

// The keys of the JSON object `j` (which must outlive this) at field `path` of `source`.
//  - Data files: Member / Require (the key must be there) and ReadIfPresent, values checked as
//    ReadValue does.
//  - Options: Get / Sub keep the caller's default for an absent key, Get converts with
//    nlohmann::json ("wrong type (...)"); Finish then rejects the keys no call asked for.
class JsonFields {
 public:
  JsonFields(const Json& j, std::string path, FieldSource source);
  // An options object: std::invalid_argument, and "<path>: must be an object" unless it is one.
  static JsonFields Options(const Json& j, std::string path, const std::string& source);

  const Json& Member(const std::string& key);  // as io_internal::Member
  template <class T>
  void Require(const std::string& key, T* value) {
    ReadValue(Member(key), source_, Name(key), value);
  }
  // Returns whether the key is there.
  template <class T>
  bool ReadIfPresent(const std::string& key, T* value) {
    const Json* v = Sub(key);
    if (v) ReadValue(*v, source_, Name(key), value);
    return v != nullptr;
  }

  template <class T>
  void Get(const std::string& key, T* value) {
    const Json* v = Sub(key);
    if (!v) return;
    try {
      *value = v->get<T>();
    } catch (const Json::exception& e) {
      Fail(Name(key), std::string("wrong type (") + e.what() + ")");
    }
  }
  // The value of `key`, or nullptr.
  const Json* Sub(const std::string& key);
  // Throws "<path.key>: unknown key" on the first key no Member / Require / Get / Sub asked for.
  void Finish() const;

  std::string Name(const std::string& key) const { return FieldName(path_, key); }
  [[noreturn]] void Fail(const std::string& field, const std::string& what) const {
    source_.Fail(field, what);
  }

 private:
  const Json& j_;
  std::string path_;
  FieldSource source_;
  std::set<std::string> used_;
};

// ---------------------------------------------------------------- cameras and transforms

// kRequired: a data file's camera; model, width, height, fx, fy, cx, cy must be there (dist may
// be absent: no distortion). kDefaults: an options camera; absent keys keep `camera`'s values.
enum class CameraKeys { kRequired, kDefaults };

// Reads the keys CameraJson writes into `camera`, without checking the camera as a whole.
void ReadCameraIntrinsics(JsonFields& fields, CameraKeys keys, Camera* camera);
Json CameraJson(const Camera& camera);

// 4 rows of 4 numbers, as Matrix4FromRows reads them.
Json Matrix4RowsJson(const Eigen::Isometry3d& T);

}  // namespace camreloc::io_internal
