// Private to map/io: the file, transform and frame helpers every data set layout reader shares.
// Errors are std::runtime_error "<path>: <what>", <what> naming the field where there is one.
#pragma once

#include <Eigen/Geometry>
#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "map/camera.h"
#include "map/io/frames_io.h"

namespace camreloc::io_internal {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

[[noreturn]] void Fail(const std::string& path, const std::string& what);

// ---------------------------------------------------------------- files

bool EndsWith(const std::string& s, const std::string& suffix);
bool StartsWith(const std::string& s, const std::string& prefix);

void RequireFile(const std::string& path);          // "no such file", "is a directory"
void RequireReadableFile(const std::string& path);  // RequireFile, then "cannot open file"
std::string ReadText(const std::string& path);     // the whole file
// "invalid JSON: ...", or a key given twice in one object (JSON parsers keep one silently).
nlohmann::json ReadJson(const std::string& path);

// Entries of `dir`, sorted (none when it cannot be listed).
std::vector<std::filesystem::path> SortedEntries(const std::filesystem::path& dir);
// Files in `dir` whose name ends with `suffix`, sorted.
std::vector<std::filesystem::path> FilesEndingWith(const std::filesystem::path& dir,
                                                   const std::string& suffix);
// The first candidate that is a regular file, or "".
std::string FirstExisting(const std::vector<std::filesystem::path>& candidates);
// Integer value of an all-digit file stem ("0000000001" -> 1), or -1.
long StemNumber(const std::filesystem::path& p);

// ---------------------------------------------------------------- rigid transforms

// Validates a rotation (finite, orthonormal within 1e-3, det +1) and returns its nearest
// rotation (SVD), so slightly non-orthonormal calibrations (KITTI Tr) become exact isometries.
Eigen::Matrix3d Orthonormalized(const Eigen::Matrix3d& R, const std::string& path,
                                const std::string& field);
// [R | t] (R checked by Orthonormalized).
Eigen::Isometry3d IsometryFrom34(const Matrix34d& M, const std::string& path,
                                 const std::string& field);
// [R t; 0 0 0 1] (last row checked within 1e-9).
Eigen::Isometry3d IsometryFrom44(const Eigen::Matrix4d& M, const std::string& path,
                                 const std::string& field);
// Unit quaternion (w, x, y, z; norm within 1e-3) and translation.
Eigen::Isometry3d IsometryFromQuaternion(double w, double x, double y, double z,
                                         const Eigen::Vector3d& t, const std::string& path,
                                         const std::string& field);

// ---------------------------------------------------------------- cameras and frames

// Pinhole camera of K; width/height 0 (they come from the image).
Camera PinholeFromK(const Eigen::Matrix3d& K);
// OpenCV distortion vector: 4 or 5 radial-tangential coefficients; none or all zero: pinhole.
void SetRadTan(const std::vector<double>& dist, const std::string& path, const std::string& field,
               Camera* camera);

// What an image file's header says: its size, "PNG" / "JPEG" (from the content, "" for another
// format, read through OpenCV), and for a PNG its bit depth and colour type.
struct ImageInfo {
  int width = 0, height = 0;
  std::string format;
  int bit_depth = 8;
  int png_color_type = -1;
};
ImageInfo ReadImageInfo(const std::string& path);

// Throws "<image>: ..." when the principal point of `camera` (sized as its image) lies outside the
// image, or when it belongs to an image scaled by a factor against this one.
void CheckImageFitsIntrinsics(const Camera& camera, const std::string& image_path);
// `camera` with the size of `image_path`, checked ("<image>: camera: ...") and fitted against it
// (CheckImageFitsIntrinsics). A surprising format (a JPEG named .png, a 16-bit PNG) is accepted and
// appended to *warnings.
Camera WithImageSize(Camera camera, const std::string& image_path,
                     std::vector<std::string>* warnings);
// The image size that `path`'s `field` states against the frame's image (its camera has the
// image's size): equal is fine; a uniform scale is an error; any other difference (the
// intrinsics were already checked against the image) is a warning, and the image's size is used.
void CheckStatedImageSize(const Frame& frame, int stated_width, int stated_height,
                          const std::string& path, const std::string& field,
                          std::vector<std::string>* warnings);
// One frame; its camera takes the image's size (WithImageSize; warnings into Frame::warnings).
Frame MakeFrame(const std::string& id, const std::string& image, const std::string& scan,
                const Camera& camera, const Eigen::Isometry3d& cam_from_lidar,
                float intensity_scale);

}  // namespace camreloc::io_internal
