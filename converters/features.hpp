#pragma once
/// @file
/// @brief HumanML3D features <-> joint positions, following humanml3d.md step by step. All
/// arithmetic is in double whatever the file's dtype; the reference's quirks are the default and
/// each has an option.

#include <cstddef>
#include <string>
#include <vector>

#include "converters/skeleton.hpp"

namespace h3d::converters {

/// @brief Decodes features (T, 12J-1) into joint positions (T, J, 3) ("recover from ric").
/// @param features row-major (T, 12J-1), m and rad
/// @param frames T (may be 0)
/// @param joints J
/// @param out row-major (T, J, 3), m; world frame Y up
void decode(const double* features, std::size_t frames, std::size_t joints, double* out);
/// @brief decode() of float32 features, each read as the double it is exactly (the same results
/// as converting them first).
void decode(const float* features, std::size_t frames, std::size_t joints, double* out);
/// @brief decode() into float32 joints: each value the float nearest to the double decode()
/// gives (no double array in between).
void decode(const double* features, std::size_t frames, std::size_t joints, float* out);
/// @brief decode() of float32 features into float32 joints.
void decode(const float* features, std::size_t frames, std::size_t joints, float* out);

/// @brief decode_finite()'s result when every value is finite.
constexpr std::size_t kAllFinite = static_cast<std::size_t>(-1);
/// @brief decode() of features from outside, each value checked as it is read (one pass over the
/// features instead of a check and a decode). @return kAllFinite and `out` decoded, or the index
/// of the first NaN or infinite value (`out` then undefined).
std::size_t decode_finite(const double* features, std::size_t frames, std::size_t joints,
                          float* out);
/// @brief decode_finite() of float32 features.
std::size_t decode_finite(const float* features, std::size_t frames, std::size_t joints,
                          float* out);

namespace detail {
/// @brief decode() without its vector path (x86 AVX): the same bits; for tests of that claim.
void decode_portable(const double* features, std::size_t frames, std::size_t joints, double* out);
/// @brief decode_portable() of float32 features into float32 joints.
void decode_portable(const float* features, std::size_t frames, std::size_t joints, float* out);
/// @brief Caps the vector path decode() and decode_finite() take, process-wide: 0 the portable
/// loop, 1 AVX, 2 AVX-512 (the default: the widest the processor has); for tests that every path
/// has the same bits. @return the cap before.
int limit_decode_vectors(int level);
/// @brief The sine and cosine of the root's heading as decode() computes them (every path the same
/// bits; within 2^-52 of libm's); for tests.
void heading_sin_cos(double angle, double& sine, double& cosine);
}  // namespace detail

/// @brief Options of the encoder. Defaults reproduce the reference encoder (feet threshold 0.002).
struct EncodeOptions {
  double feet_threshold = 0.002;  ///< m^2 per frame: squared foot displacement below it is contact
  double forward_sigma = 20.0;    ///< frames, Gaussian smoothing of the facing direction in the IK
  /// Reference quirk: the IK's facing direction uses (J_lhip - J_rhip) + (J_rshoulder -
  /// J_lshoulder) because the reference unpacks its face-joint tuple in the wrong order. false:
  /// (J_rhip - J_lhip) + ...
  bool swapped_ik_hips = true;
  /// Reference quirk: the root rotation of frame 0 is forced to identity.
  bool identity_first_root = true;
  /// Step 1: rebuild the motion on the target skeleton (the reference always does).
  bool uniform_skeleton = true;

  /// @brief false with a reason when an option is out of range.
  bool IsValid(std::string* why) const;
};

/// @brief The names of the reference quirks an encoder's user may correct (h3d convert --fix, the
/// Python module's fix=): "ik-hips" (swapped_ik_hips = false), "first-root" (identity_first_root =
/// false).
inline const std::vector<std::string> kEncodeFixes{"ik-hips", "first-root"};

/// @brief Turns off the quirk each name of kEncodeFixes names. @throws h3d::Error on another name.
void apply_encode_fixes(const std::vector<std::string>& fixes, EncodeOptions& opt);

/// @brief Scratch space of the encoder; reuse one per thread to avoid allocations.
struct EncodeWorkspace {
  std::vector<double> pos, glob;   // (T, J, 3)
  std::vector<double> fwd, fwd_s;  // (T, 2) facing x, z; filter scratch
  std::vector<double> root_rot;    // (T, 4)
};

/// @brief Encodes joint positions (T, J, 3) into features (T-1, 12J-1) ("process file").
/// @param joints row-major (T, J, 3), m, Y up; J must equal skel.joints()
/// @param frames T >= 2
/// @param out row-major (T-1, 12J-1)
/// @throws h3d::Error for degenerate input (fewer than 2 frames, zero-length bones, a body whose
/// facing direction is undefined, non-finite values).
void encode(const double* joints, std::size_t frames, const Skeleton& skel,
            const EncodeOptions& opt, EncodeWorkspace& ws, double* out);

/// @brief Convenience form: returns (T-1) * (12J-1) values.
std::vector<double> encode(const std::vector<double>& joints, std::size_t frames,
                           const Skeleton& skel, const EncodeOptions& opt = {});

}  // namespace h3d::converters
