#pragma once
// Internal: which instruction-set variant of AnglePredictor's block functions runs. Each variant
// register-blocks the layers for its registers (AVX-512: 8 outputs x 32 samples, 16 zmm
// accumulators; AVX2 + FMA: 6 outputs x 16 samples, 12 ymm accumulators; default: 4 outputs x 8
// samples of 4-wide vectors, any CPU). The best one this CPU runs is chosen once, or the one
// $H3D_ISA names (default, avx2, avx512); tests and benchmarks switch between them here.

namespace h3d::mapper::detail {

enum class PredictorIsa { kDefault, kAvx2, kAvx512 };

inline constexpr PredictorIsa kPredictorIsas[] = {PredictorIsa::kDefault, PredictorIsa::kAvx2,
                                                  PredictorIsa::kAvx512};

/// @brief "default", "avx2", "avx512": the names $H3D_ISA takes.
const char* isa_name(PredictorIsa isa);
/// @brief Built into this binary (the AVX variants on x86 only).
bool isa_compiled(PredictorIsa isa);
/// @brief Built in and runnable on this CPU.
bool isa_supported(PredictorIsa isa);
/// @brief The variant predictions use: the one set_predictor_isa() chose, else $H3D_ISA's, else
/// the best supported. @throws h3d::Error when $H3D_ISA names an unknown or unsupported variant.
PredictorIsa predictor_isa();
/// @brief Makes every AnglePredictor of the process use `isa` from its next predict().
/// @throws h3d::Error when this CPU cannot run it.
void set_predictor_isa(PredictorIsa isa);

}  // namespace h3d::mapper::detail
