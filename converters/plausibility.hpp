#pragma once
/// @file
/// @brief Checks that decoded motion looks like a person: the usual sign of a wrong Mean/Std pair
/// (or of features that were never normalised) is bones of absurd length and a pelvis far off the
/// floor.

#include <cstddef>
#include <string>
#include <vector>

#include "converters/skeleton.hpp"

namespace h3d::converters {

/// @brief Limits of what is plausible.
struct PlausibilityLimits {
  double bone_rel_error = 0.30;  ///< median bone length may differ from the target by this fraction
  double root_min = -0.10;       ///< m, median pelvis height
  double root_max = 2.00;        ///< m
};

/// @brief Warnings (empty when plausible) about joints (frames, J, 3) on `skel`.
std::vector<std::string> plausibility_warnings(const double* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim = {});
/// @brief plausibility_warnings() of float32 joints (each value read as the double it is).
std::vector<std::string> plausibility_warnings(const float* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim = {});

namespace detail {
/// @brief Caps the vector paths of plausibility_warnings(), process-wide: 0 the scalar loops, 1
/// AVX2, 2 AVX-512 (the default: the widest the processor has); for tests that every path gives
/// the same warnings. @return the cap before.
int limit_plausibility_vectors(int level);
}  // namespace detail

}  // namespace h3d::converters
