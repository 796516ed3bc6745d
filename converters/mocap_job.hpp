#pragma once
/// @file
/// @brief `h3d bvh import` and `h3d bvh export` as batch jobs (batch::plan + batch::run: sharding,
/// --skip-existing, atomic outputs, progress, per-file failures, summary).

#include <string>
#include <vector>

#include "converters/bvh_export.hpp"
#include "converters/convert_job.hpp"
#include "converters/mocap.hpp"
#include "formats/batch.hpp"

namespace h3d::converters {

/// @brief File name endings a folder input of `h3d bvh import` expands to.
const std::vector<std::string>& mocap_suffixes();

/// @brief Options every batch command shares (as in ConvertJob).
struct MocapRun {
  std::vector<std::string> inputs;
  std::string output;
  int threads = 0;
  bool quiet = false, skip_existing = false, sync = false;
  std::string shard, summary_path, command_line;
};

/// @brief A whole `h3d bvh import` run. Outputs form a HumanML3D root: `--to joints` writes
/// OUT/new_joints/NAME.npy (T, 22, 3); `--to features` writes OUT/new_joint_vecs/NAME.npy
/// (T-1, 263) and its decoding OUT/new_joints/NAME.npy (T-1, 22, 3), as the corpus pairs them.
/// `flat` writes the main output as OUT/NAME.npy instead.
struct MocapImportJob {
  MocapRun run;
  ImportOptions import;
  Target to = Target::kJoints;
  EncodeOptions encode;
  bool flat = false;
};

/// @brief Plans the inputs (files of any type; folders: every file with a mocap_suffixes() ending).
/// @throws h3d::Error on missing inputs or colliding outputs.
std::vector<batch::Job> plan_mocap_import(const MocapImportJob& job);

/// @brief Imports every planned file; failures are reported per file.
batch::Summary run_mocap_import(const MocapImportJob& job, std::vector<batch::Job> jobs);

/// @brief A whole `h3d bvh export` run: each (T, 22, 3) or (T, 66) joint clip, or (T, 263) feature
/// clip (decoded first), becomes OUT/NAME.bvh. HumanML3D roots are read from new_joints/.
struct BvhExportJob {
  MocapRun run;
  BvhExportOptions bvh;
};

std::vector<batch::Job> plan_bvh_export(const BvhExportJob& job);
batch::Summary run_bvh_export(const BvhExportJob& job, std::vector<batch::Job> jobs);

}  // namespace h3d::converters
