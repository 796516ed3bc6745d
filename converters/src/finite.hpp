#pragma once
// Whether n values are all finite (no NaN, no infinity): the check every clip from outside passes
// before it is converted. Vectorised (AVX2 where the processor has it); the same answer on every
// path.

#include <cstddef>

namespace h3d::converters::detail {

bool all_finite(const double* v, std::size_t n);
bool all_finite(const float* v, std::size_t n);

}  // namespace h3d::converters::detail
