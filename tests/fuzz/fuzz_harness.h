// The fuzz harness's engine: deterministic mutations of valid files, each case run against a loader
// in-process (and, for a sample, as a `rayfusion` child process), and the outcome judged against the one
// contract every loader of RayFusion has: a bad file ends in a rayfusion::Error naming the file, or (for a
// reader) in the frame skipped with a warning naming the file. Anything else is a failure: another exception
// type, an error that does not say which file, a silently accepted corrupt file, a crash, a hang, or memory
// beyond a bound.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/non_copyable.h"

namespace rayfusion::fuzz {

namespace fs = std::filesystem;

// SplitMix64: the same numbers on every platform and standard library, so every run makes the same cases.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next();
  uint64_t Below(uint64_t n);  // uniform in [0, n), n > 0
 private:
  uint64_t state_;
};

// What a file is, for the mutations that fit it.
enum class FileKind {
  kColourImage,  // png or jpg colour image
  kDepthImage,   // 16-bit single-channel png (depth, sparse depth, ground truth)
  kMaskImage,    // single-channel png of any depth (VOID validity map)
  kNumbers,      // text of whitespace-separated numbers (pose, K, OXTS, calibration "key: values", poses.txt)
  kList,         // text whose lines name paths or folders (VOID list files, ScanNet split files)
  kTimestampList,  // TUM's "# comments" then "timestamp values..." lines (rgb.txt, depth.txt, groundtruth.txt)
};

struct FileTarget {
  FileTarget(fs::path rel_path, FileKind file_kind) : rel(std::move(rel_path)), kind(file_kind) {}
  fs::path rel;           // relative to the dataset's root
  FileKind kind;
  // kNumbers: how many leading numeric tokens the reader uses (-1 = all); NaN / Inf / garbage go there only.
  int used_numbers = -1;
  // Images: whether the reader checks the size against the frame's other images (ScanNet colour is resized
  // to the depth resolution by design, so another size is valid there).
  bool size_checked = true;
  // kList: whether a line names a file (VOID) or a folder (a ScanNet scene); the path mutations differ.
  bool lines_name_files = true;
  // kTimestampList: whether each line's values are a pose "tx ty tz qx qy qz qw" (groundtruth.txt; else a
  // file name).
  bool timestamp_pose_lines = false;
  // kNumbers: other counts of numbers that are a valid file too (a 4x4 pose cut after 12 numbers is a valid
  // 3x4 pose), which a truncation must not produce.
  std::vector<size_t> also_valid_counts;
};

// One mutation of one file of a valid dataset.
struct Case {
  std::string name;       // "<file> <mutation>", printed for a failure
  fs::path rel;           // the mutated file, relative to the root
  std::function<void(const fs::path& root)> apply;
  // The mutation may leave a valid file (a jpeg has no checksum: changed bytes in its entropy-coded data
  // decode to other pixels); reading it without a word is then acceptable too.
  bool may_stay_valid = false;
  std::vector<std::string> also_names;  // other strings that name the problem (a path a list now points at)
  // An error must also contain this (an absurd header's claimed size: proof that the header was checked
  // before decoding, rather than the decoder failing to allocate or to read the pixels).
  std::string must_mention;
};

// Every mutation of every target, deterministic in `seed`.
std::vector<Case> MakeCases(const std::vector<FileTarget>& targets, const fs::path& pristine_root, uint64_t seed);

enum class Outcome { kError, kSkip, kValid, kFailure };
const char* OutcomeName(Outcome outcome);

struct Result {
  Outcome outcome = Outcome::kFailure;
  std::string detail;  // the message that decided it
};

// True when `message` names the case's file: its absolute path, its path relative to the root, its last two
// components, or one of the case's other names.
bool NamesFile(const std::string& message, const Case& c, const fs::path& root);

// With RAYFUSION_FUZZ_VERBOSE=1 in the environment, every case's outcome is printed (else only failures).
bool Verbose();

// Counts the outcomes of a group of cases and keeps every failure's description.
class Tally {
 public:
  void Add(const Case& c, const Result& r);
  int64_t cases() const { return cases_; }
  int64_t count(Outcome o) const;
  const std::vector<std::string>& failures() const { return failures_; }
  // "fuzz <what>: 84 cases: 50 errors naming the file, 22 skips with a warning naming it, 12 read as valid, 0 failures"
  std::string Summary(const std::string& what) const;

 private:
  int64_t cases_ = 0;
  std::map<Outcome, int64_t> counts_;
  std::vector<std::string> failures_;
};

// Prints the summaries of the in-process cases (`what`) and of the child processes (`children_what`), and
// fails the test with each failure, a child's preceded by `child_prefix`.
void ReportTallies(const Tally& tally, const std::string& what, const Tally& children, const std::string& children_what,
                   const std::string& child_prefix);

// Copies the pristine dataset to `root` (replacing what is there), for one case.
void ResetCopy(const fs::path& pristine, const fs::path& root);

// Captures what spdlog logs (every level) while alive, so that a skip's warning can be checked.
class LogCapture : NonCopyable {
 public:
  LogCapture();
  ~LogCapture();
  std::string Text() const;
  void Clear();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Runs `load` (which throws on a bad file and returns the notes it gathered) and judges the outcome:
// rayfusion::Error naming the file -> kError; no exception and a warning or note naming the file -> kSkip;
// no exception and nothing said -> kValid when the mutation may stay valid, else a failure; any other
// exception, an error not naming the file, or a case over `max_seconds` -> a failure.
Result RunInProcess(const Case& c, const fs::path& root, const std::function<std::vector<std::string>()>& load,
                    double max_seconds = 20.0);

// Runs the `rayfusion` binary with `args` as a child (memory bounded by RLIMIT_AS, killed after
// `timeout_s`) and judges it: exit 1 with an error naming the file -> kError; exit 0 with output naming the
// file -> kSkip (or kValid when the mutation may stay valid); a signal, a hang, another exit code, an abort
// or uncaught exception, or a message not naming the file -> a failure.
Result RunChild(const Case& c, const fs::path& root, const std::vector<std::string>& args, double timeout_s = 60.0,
                uint64_t address_space_bytes = uint64_t{3} << 30);

// The `rayfusion` binary (RAYFUSION_BINARY_DIR, set by ctest; else build/ in the source folder).
std::string RayfusionBinary();

// While alive, the address space of this process may grow by at most `extra_bytes` (RLIMIT_AS): a loader that
// allocates for an absurd header fails instead of taking the machine's memory.
class ScopedMemoryBound : NonCopyable {
 public:
  explicit ScopedMemoryBound(uint64_t extra_bytes);
  ~ScopedMemoryBound();

 private:
  uint64_t previous_soft_ = 0;
  bool set_ = false;
};

}  // namespace rayfusion::fuzz
