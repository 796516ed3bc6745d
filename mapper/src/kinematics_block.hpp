#pragma once
// Internal: forward kinematics of up to 8 frames at once, the frames in the lanes of AVX-512
// registers, for the network mapper's per-frame summary (every frame's NPR and closest pair). Its
// sines and cosines are its own (sin_cos8()), within an ulp or two of libm's, so that its frames
// agree with forward_kinematics()'s to about 1e-15, not to the bit: the IK, the reports and `h3d
// fk` keep forward_kinematics().

#include <cstddef>
#include <vector>

#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper::detail {

/// @brief The lanes of the block path: 8 where it runs (AVX-512), 0 elsewhere (and under
/// limit_fk_block(0)); callers then use forward_kinematics() frame by frame.
std::size_t fk_block_lanes();

/// @brief One link's frame for the 8 frames of a block: R (row-major, 9 rows) then p (3 rows),
/// each row the 8 frames' values.
struct alignas(64) LaneFrame {
  double v[12][8];
};

/// @brief X_BL of every link (indexed by link) for a block of frames.
struct FkBlock {
  std::vector<LaneFrame> X;
};

/// @brief X_BL of every link for n frames of angles (row f at q + f * stride, model.dof() values
/// each), frame f in lane f (lanes past n repeat the last frame). Values up to about 1e5 rad; the
/// angles of a clip are clamped to the joint limits before.
/// @throws h3d::Error unless 0 < n <= fk_block_lanes().
void forward_kinematics_block(const RobotModel& model, const double* q, std::size_t stride,
                              std::size_t n, FkBlock& out);

/// @brief One lane of one link's frame in that layout (a LaneFrame's 96 doubles at `frame`).
void lane_frame(const double* frame, std::size_t lane, Frame<double>& X);

/// @brief The X_BL of `links` at one lane of a block into fk (resized to the block's links; the
/// other entries and X_RL are not filled).
void block_frame(const FkBlock& block, std::size_t lane, const std::vector<int>& links,
                 FkData<double>& fk);

/// @brief sin and cos of 8 values: within an ulp of libm's for |x| <= 100, two up to 1e5; beyond
/// that (and for NaN, infinity) libm's, lane by lane. For the tests.
void sin_cos8(const double* x, double* s, double* c);

/// @brief Caps the block path, process-wide: 0 off, 1 on where the processor has AVX-512 (the
/// default); for tests. @return the cap before.
int limit_fk_block(int level);

}  // namespace h3d::mapper::detail
