#pragma once
// The encoder's --fix values, shared by the commands that encode features (h3d convert, bvh
// import, import): each corrects one reference quirk of converters::EncodeOptions.

#include <string>
#include <vector>

#include "converters/features.hpp"

namespace h3d::cli {

/// The values --fix accepts.
inline const std::vector<std::string> kEncodeFixes{"ik-hips", "first-root"};

/// Turns off the quirk each --fix value names.
inline void apply_encode_fixes(const std::vector<std::string>& fixes,
                               converters::EncodeOptions& encode) {
  for (const std::string& f : fixes) {
    if (f == "ik-hips") encode.swapped_ik_hips = false;
    if (f == "first-root") encode.identity_first_root = false;
  }
}

}  // namespace h3d::cli
