#pragma once
/// @file
/// @brief PNG writing (8-bit RGB, zlib): the figures' image format, without an image library.
/// Deterministic: the same pixels give the same bytes (for one zlib version).

#include <cstddef>
#include <cstdint>
#include <string>

namespace h3d::png {

/// @brief Encodes an RGB image (3 bytes per pixel, rows `stride` bytes apart; 0 = 3 * width) as a
/// PNG: one filter per row (the one with the smallest sum of absolute values), deflate at a fast
/// level. @throws h3d::Error for a zero or too large size, or a stride shorter than a row.
std::string encode_rgb(const std::uint8_t* rgb, int width, int height, std::size_t stride = 0);

}  // namespace h3d::png
