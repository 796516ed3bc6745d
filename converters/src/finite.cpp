// All values finite? (see finite.hpp)

#include "converters/src/finite.hpp"

#include <cstdint>
#include <cstring>

namespace h3d::converters::detail {

namespace {

// Branch-free test of the exponent bits (all ones for NaN and infinity), so that the loop
// vectorises: adding 1 at the lowest exponent bit carries into the sign bit, and only then. Four
// 32-byte accumulators of GCC's vector types keep the loop at the speed of the loads; AVX2 where
// the processor has it, two SSE2 halves otherwise; the same bits either way.
template <class U, class V>
[[gnu::always_inline]] inline bool all_finite_bits(const V* v, std::size_t n) {
  static_assert(sizeof(U) == sizeof(V));
  constexpr int kBits = 8 * sizeof(U);
  constexpr U kExp = sizeof(U) == 8 ? U(0x7FF0000000000000ull) : U(0x7F800000u);
  constexpr U kExpLow = sizeof(U) == 8 ? U(0x0010000000000000ull) : U(0x00800000u);
  constexpr std::size_t kLanes = 32 / sizeof(U);
  typedef U Vec __attribute__((vector_size(32)));
  Vec a0{}, a1{}, a2{}, a3{};
  const Vec e = Vec{} + kExp, l = Vec{} + kExpLow;
  std::size_t i = 0;
  for (; i + 4 * kLanes <= n; i += 4 * kLanes) {
    Vec x0, x1, x2, x3;
    std::memcpy(&x0, v + i, 32);
    std::memcpy(&x1, v + i + kLanes, 32);
    std::memcpy(&x2, v + i + 2 * kLanes, 32);
    std::memcpy(&x3, v + i + 3 * kLanes, 32);
    a0 |= (x0 & e) + l;
    a1 |= (x1 & e) + l;
    a2 |= (x2 & e) + l;
    a3 |= (x3 & e) + l;
  }
  a0 |= a1 | a2 | a3;
  U bad = 0;
  for (std::size_t k = 0; k < kLanes; ++k) bad |= a0[k];
  for (; i < n; ++i) {
    U bits;
    std::memcpy(&bits, v + i, sizeof(U));
    bad |= (bits & kExp) + kExpLow;
  }
  return (bad >> (kBits - 1)) == 0;
}

}  // namespace

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__SANITIZE_ADDRESS__)
__attribute__((target_clones("avx2", "default")))
#endif
bool all_finite(const double* v, std::size_t n) {
  return all_finite_bits<std::uint64_t>(v, n);
}

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__SANITIZE_ADDRESS__)
__attribute__((target_clones("avx2", "default")))
#endif
bool all_finite(const float* v, std::size_t n) {
  return all_finite_bits<std::uint32_t>(v, n);
}


}  // namespace h3d::converters::detail
