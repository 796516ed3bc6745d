#pragma once
/// @file
/// @brief Operations on whole clips: denormalisation, cutting, Gaussian smoothing along time,
/// mirroring.

#include <cstddef>
#include <vector>

#include "converters/skeleton.hpp"
#include "formats/corpus.hpp"

namespace h3d::converters {

/// @brief scipy.ndimage.gaussian_filter1d's kernel: radius int(truncate * sigma + 0.5), normalised.
std::vector<double> gaussian_kernel(double sigma, double truncate = 4.0);

/// @brief Gaussian-filters every column of a row-major (frames, cols) array along time (axis 0),
/// edge mode "nearest", in place; identical to scipy's gaussian_filter1d(x, sigma, axis=0,
/// mode='nearest'). `scratch` is reused storage. sigma <= 0 leaves the data unchanged.
void gaussian_filter_time(double* data, std::size_t frames, std::size_t cols, double sigma,
                          std::vector<double>& scratch);

/// @brief x * std + mean per column of a row-major (frames, dim) array.
/// @throws h3d::Error when the pair's dimension is not `dim`.
void denormalize(double* features, std::size_t frames, std::size_t dim,
                 const corpus::Normalization& n);

/// @brief (x - mean) / std per column.
void normalize(double* features, std::size_t frames, std::size_t dim,
               const corpus::Normalization& n);

/// @brief Mirrors joint positions (frames, J, 3) in place: negate x, then swap left and right
/// joints.
void mirror_joints(double* joints, std::size_t frames, const Skeleton& skel);

/// @brief Makes every bone's length constant over time (generated motion, whose joints a network
/// placed one by one, drifts): from the root outwards, each joint is moved along its bone's
/// direction so that the bone has its median length over the clip (a zero-length bone takes the
/// skeleton's rest direction). The root and all bone directions are kept. Returns the largest
/// change of a bone's length, m. Parents must precede their children (as in HumanML3D's order).
double fix_bone_lengths(double* joints, std::size_t frames, const Skeleton& skel);

}  // namespace h3d::converters
