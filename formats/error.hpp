#pragma once
/// @file
/// @brief The one exception type every h3dkit module throws for bad input.

#include <stdexcept>
#include <string>

namespace h3d {

/// @brief Bad input from outside (a file, an argument): the message names the file and the problem.
///
/// `what()` is "FILE: PROBLEM" when a file is known, "PROBLEM" otherwise.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& problem) : std::runtime_error(problem), problem_(problem) {}
  Error(const std::string& file, const std::string& problem)
      : std::runtime_error(file.empty() ? problem : file + ": " + problem),
        file_(file),
        problem_(problem) {}

  /// @brief The file the problem is in ("" when it is not about a file).
  const std::string& file() const { return file_; }
  /// @brief The problem alone, without the file name.
  const std::string& problem() const { return problem_; }

 private:
  std::string file_;
  std::string problem_;
};

}  // namespace h3d
