#pragma once
// Decoding a human clip that a mapper command read: what h3d map, h3d report and h3d pipeline share.

#include <cstddef>
#include <string>
#include <vector>

#include "converters/convert_job.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"

namespace h3d::cli {

/// @brief Converts ws.input (already loaded) to HumanML3D joints in ws.joints (double, T x 66) and
/// `out` (float32): (T, 263) features are decoded, (T, 22, 3) or (T, 66) joints taken as they are
/// (leading size-1 dimensions ignored; one (1, 22, 3) frame handled). @return T.
/// @param expected what the command takes, for the error on another shape ("expected ... got shape").
/// @throws h3d::Error on another shape, another joint count, or what convert_clip() rejects.
inline std::size_t decode_human(const converters::ClipOptions& opt, converters::ClipWorkspace& ws,
                                converters::ClipOutput& out, const std::string& expected) {
  auto& shp = ws.input.shape;
  while (shp.size() > 3 && shp.front() == 1) shp.erase(shp.begin());
  if (shp == std::vector<std::size_t>{1, 22, 3}) shp = {1, 66};
  converters::ClipShape cs;
  try {
    cs = converters::classify(shp);
  } catch (const Error&) {
    throw Error("expected " + expected + ", got shape " + npy::shape_str(shp));
  }
  if (cs.joints != 22)
    throw Error("expected the 22 joints of HumanML3D, got shape " + npy::shape_str(shp));
  converters::convert_clip(opt, ws, out);
  return out.shape[0];
}

}  // namespace h3d::cli
