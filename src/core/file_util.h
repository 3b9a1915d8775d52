// Small filesystem helpers shared by every layer: reading whole text files with errors that name the file,
// and (core/atomic_file.h) the atomic writes every writer goes through.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/atomic_file.h"

namespace rayfusion {

// Reads a whole text file; throws rayfusion::Error naming the file when it is missing or unreadable.
std::string ReadTextFile(const std::filesystem::path& path);

// Reads whitespace-separated numbers from a text file (e.g. a 4x4 pose or a 3x3 K). Throws naming the
// file on a missing file, a token that is not a number, or a count different from `expected_count`
// (any count accepted when expected_count < 0).
std::vector<double> ReadNumbers(const std::filesystem::path& path, int expected_count = -1);

// Non-empty lines of a text file, trimmed; lines starting with '#' are skipped.
std::vector<std::string> ReadLines(const std::filesystem::path& path);

// Creates `dir` (and parents); throws naming it on failure.
void EnsureDirectory(const std::filesystem::path& dir);

}  // namespace rayfusion
