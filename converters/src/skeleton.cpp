#include "converters/skeleton.hpp"

namespace h3d::converters {

int Skeleton::find(const std::string& name) const {
  for (std::size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return static_cast<int>(i);
  return -1;
}

const Skeleton& Skeleton::humanml3d() {
  static const Skeleton s = [] {
    Skeleton k;
    k.names = {"pelvis",     "left_hip",      "right_hip",      "spine1",      "left_knee",
               "right_knee", "spine2",        "left_ankle",     "right_ankle", "spine3",
               "left_foot",  "right_foot",    "neck",           "left_collar", "right_collar",
               "head",       "left_shoulder", "right_shoulder", "left_elbow",  "right_elbow",
               "left_wrist", "right_wrist"};
    k.parents = {-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19};
    k.raw_offsets = {{0, 0, 0},  {1, 0, 0},  {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, -1, 0},
                     {0, 1, 0},  {0, -1, 0}, {0, -1, 0}, {0, 1, 0}, {0, 0, 1},  {0, 0, 1},
                     {0, 1, 0},  {1, 0, 0},  {-1, 0, 0}, {0, 0, 1}, {0, -1, 0}, {0, -1, 0},
                     {0, -1, 0}, {0, -1, 0}, {0, -1, 0}, {0, -1, 0}};
    // Bone lengths of every processed clip (humanml3d.md; they agree across clips to 2e-7).
    k.target_lengths = {0,         0.1030740, 0.1098834, 0.1315682, 0.3936232, 0.3901882,
                        0.1431902, 0.4324330, 0.4256434, 0.0573647, 0.1433818, 0.1494191,
                        0.2193600, 0.1374868, 0.1433828, 0.1030392, 0.1316140, 0.1229844,
                        0.2568399, 0.2630919, 0.2660118, 0.2698763};
    k.chains = {{0, 2, 5, 8, 11},
                {0, 1, 4, 7, 10},
                {0, 3, 6, 9, 12, 15},
                {9, 14, 17, 19, 21},
                {9, 13, 16, 18, 20}};
    k.face_joints = {2, 1, 17, 16};
    k.leg_joints = {5, 8};
    k.feet_left = {7, 10};
    k.feet_right = {8, 11};
    k.mirror_pairs = {{1, 2}, {4, 5}, {7, 8}, {10, 11}, {13, 14}, {16, 17}, {18, 19}, {20, 21}};
    return k;
  }();
  return s;
}

}  // namespace h3d::converters
