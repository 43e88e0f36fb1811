// Rigid transforms given as 16 numbers (4x4 row-major), the form of the CLI's --prior and
// --cam-from-map and of the eval priors file: one parser, one set of checks.
#pragma once

#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace camreloc {

// Parses 16 numbers, row-major, into *T. A rigid transform has finite entries, the last row
// 0 0 0 1, and a rotation block that is orthonormal within 1e-3 with determinant +1; the
// rotation is kept as given (not re-orthonormalized). Returns false with the reason in *why
// ("expected 16 numbers (4x4 row-major), got 12", ...) otherwise; callers add the name.
bool ParseRigidRowMajor(const std::vector<double>& m, Eigen::Isometry3d* T, std::string* why);

// The same, throwing std::invalid_argument "<what>: <reason>".
Eigen::Isometry3d RigidFromRowMajor(const std::vector<double>& m, const std::string& what);

// The 16 numbers of T, row-major.
std::vector<double> RowMajor(const Eigen::Isometry3d& T);

}  // namespace camreloc
