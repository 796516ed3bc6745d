#pragma once
/// @file
/// @brief The figures of a clip's report page, as PNG (OpenCV) or GIF bytes: per-limb error
/// heatmaps over time, human against robot end-effector trajectories, joint angles against their
/// limits and velocities against the velocity limits, a timeline of the other metrics, and stick
/// figures of the human and the robot side by side (front and side views) at chosen frames or as
/// an animated GIF. Deterministic: the same metrics give the same bytes.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "mapper/robot_model.hpp"
#include "validate/metrics.hpp"

namespace h3d::validate {

/// @brief Position (normalised) and rotation (degrees) errors of the 4 limbs over time, one row
/// per limb, colour = error (viridis, one scale per panel); the worst frame marked.
std::string npr_heatmap_png(const ClipMetrics& m);

/// @brief Per limb, the human's (dashed) and the robot's (solid) end-effector position x, y, z
/// (normalised spec units) over time.
std::string trajectories_png(const ClipMetrics& m);

/// @brief Every joint's angle (rad) over time between its limits (red dashed lines).
std::string joint_angles_png(const ClipMetrics& m);

/// @brief Every joint's velocity (rad/s) over time between +- its velocity limit.
std::string joint_velocities_png(const ClipMetrics& m);

/// @brief Per frame: total NPR, max velocity / limit, min limit margin, self-collision depth, the
/// hip coupling's common foot heading (human and robot) and, with human joints, foot sliding.
std::string timeline_png(const ClipMetrics& m);

/// @brief Frames worth drawing: first, worst (largest NPR), middle, last (sorted, distinct).
std::vector<std::size_t> default_stick_frames(const ClipMetrics& m);

/// @brief One row per frame: the human skeleton (front and side view, turned to face the viewer;
/// only when the clip has joints) beside the robot (front and side view of FK(angles) in the torso
/// frame: links as lines, collision capsules shaded, pairs in contact in red).
/// @throws h3d::Error for a frame out of range.
std::string stick_figures_png(const ClipInput& clip, const ClipMetrics& m,
                              const mapper::RobotModel& model,
                              const std::vector<std::size_t>& frames);

/// @brief The stick-figure row of every `step`-th frame as an animated GIF at the clip's rate
/// divided by `step` (step 0: chosen so that at most `max_frames` are drawn).
std::string stick_animation_gif(const ClipInput& clip, const ClipMetrics& m,
                                const mapper::RobotModel& model, std::size_t step = 0,
                                std::size_t max_frames = 200);

/// @brief An RGB image, row-major, 3 bytes per pixel.
struct RgbImage {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;
};

/// @brief The fixed 256-colour palette of encode_gif() (6 x 6 x 6 colour cube + 40 greys), RGB.
const std::vector<std::uint8_t>& gif_palette();

/// @brief Palette index encode_gif() uses for an RGB colour.
std::uint8_t gif_palette_index(std::uint8_t r, std::uint8_t g, std::uint8_t b);

/// @brief An animated GIF89a (looping, LZW, gif_palette()) of frames of one size.
/// @param delay_cs delay between frames in hundredths of a second.
/// @throws h3d::Error when there are no frames or their sizes differ.
std::string encode_gif(const std::vector<RgbImage>& frames, int delay_cs);

}  // namespace h3d::validate
