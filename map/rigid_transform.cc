#include "map/rigid_transform.h"

#include <stdexcept>

namespace camreloc {

bool ParseRigidRowMajor(const std::vector<double>& m, Eigen::Isometry3d* T, std::string* why) {
  if (m.size() != 16) {
    *why = "expected 16 numbers (4x4 row-major), got " + std::to_string(m.size());
    return false;
  }
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = m[i];
  if (!M.allFinite()) {
    *why = "non-finite entry";
    return false;
  }
  if (!M.row(3).isApprox(Eigen::RowVector4d(0, 0, 0, 1))) {
    *why = "not a rigid 4x4 transform (row-major): last row must be 0 0 0 1";
    return false;
  }
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  if (!(R * R.transpose()).isIdentity(1e-3) || R.determinant() < 0.0) {
    *why = "not a rigid 4x4 transform (row-major): rotation not orthonormal with determinant +1";
    return false;
  }
  T->matrix() = M;
  return true;
}

Eigen::Isometry3d RigidFromRowMajor(const std::vector<double>& m, const std::string& what) {
  Eigen::Isometry3d T;
  std::string why;
  if (!ParseRigidRowMajor(m, &T, &why)) throw std::invalid_argument(what + ": " + why);
  return T;
}

std::vector<double> RowMajor(const Eigen::Isometry3d& T) {
  std::vector<double> m(16);
  for (int i = 0; i < 16; ++i) m[i] = T.matrix()(i / 4, i % 4);
  return m;
}

}  // namespace camreloc
