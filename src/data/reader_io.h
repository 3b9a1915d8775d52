// What the dataset readers share besides their skeleton (data/indexed_dataset.h): the reader options from
// the config (root, frame step, caps, bad-frame policy), frame selection with counted skips, natural file
// ordering, numbered text lines, and image decoding that turns every missing, truncated, corrupt or mistyped
// file into a rayfusion::Error naming the file.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/sequence_dataset.h"
#include "geometry/intrinsics.h"
#include "geometry/pose.h"

namespace rayfusion {

class Config;

// data.* keys every reader honours, for one split (from DataOptions, data/data_options.h).
struct ReaderOptions {
  std::filesystem::path root;             // data.root
  std::string split_name;                 // value of data.<split>_split for the requested split
  std::string split_key;                  // "data.train_split" etc. (for error messages)
  int64_t frame_step = 1;                 // data.frame_step (frames)
  int64_t max_frames_per_sequence = 0;    // data.max_frames_per_sequence (0 = all)
  int64_t max_sequences = 0;              // data.max_sequences (0 = all)
  bool bad_frame_is_error = false;        // data.bad_frame_policy == "error"
  // data.<split>_frames: [first, end) candidate frame indices of every sequence (end 0 = to the last), so
  // that one recording can give training frames and held-out test frames.
  int64_t first_frame = 0;
  int64_t end_frame = 0;

  static ReaderOptions FromConfig(const Config& cfg, Split split);
};

// The config key naming the split's value: "data.train_split", "data.val_split" or "data.test_split".
std::string SplitKey(Split split);
// The config key of the split's frame range: "data.train_frames", "data.val_frames" or "data.test_frames".
std::string FramesKey(Split split);

// Which candidate frames a sequence returns: every frame_step-th candidate of [first_frame, end_frame)
// (counted from first_frame), minus those `why_invalid` rejects (a non-empty reason naming the file, e.g.
// "<scene>/depth/3.png: depth image does not exist"), up to max_frames_per_sequence. Candidates past the cap
// are never checked, so indexing costs no more than the frames used. Each rejected frame is logged (spdlog
// warn, the first kMaxWarnedSkips of a call; the rest are counted in the note DatasetIndex::AddSequence
// makes); with bad_frame_is_error, a rejected frame throws its reason.
struct FrameSelection {
  static constexpr int64_t kMaxWarnedSkips = 5;   // per-frame warnings per sequence
  static constexpr size_t kMaxListedSkips = 3;    // reasons kept for the note
  std::vector<int64_t> kept;                // candidate indices, in order
  int64_t num_skipped = 0;                  // rejected candidates
  std::vector<std::string> skip_reasons;    // the first kMaxListedSkips reasons, in order
};
FrameSelection SelectFrames(int64_t num_candidates, const ReaderOptions& options,
                            const std::function<std::string(int64_t)>& why_invalid);

// The note for a sequence's skipped frames, or "" when none was: "<where>: skipped 1 frame: <reason>",
// "<where>: skipped 7 frames: <r1>; <r2>; <r3>; and 4 more". DatasetIndex::AddSequence records it, so that
// the run's notes (rayfusion data, training's log.jsonl, eval's metrics.json) say what was left out.
std::string SkippedFramesNote(const std::string& where, const FrameSelection& selection);
// The end of a reader's "no sequence with usable frames" error: what its notes say was left out and why
// (" (sequence x: skipped 2 frames: <reason>; ...)"), so that the error itself names the files; "" without notes.
std::string WhatWasLeftOut(const std::vector<std::string>& notes);

// Why the frame's file `path` cannot be used, or "" when it is a regular file: "<path>: <what> does not
// exist" (or "is not a file"). For SelectFrames' reasons: a frame's missing file skips that frame.
std::string WhyMissing(const std::filesystem::path& path, const std::string& what);
// Reads the numbers of a per-frame text file (a pose, an OXTS packet) into *values; returns why it cannot
// (missing, unreadable, not numbers: the message names the file) or "".
std::string ReadFrameNumbers(const std::filesystem::path& path, const std::string& what, std::vector<double>* values);
// Reads and validates a per-frame 4x4 (or 3x4) camera-to-world pose file into *pose; returns why it is
// unusable (missing, unreadable, non-finite, not rigid; naming the file) or "".
std::string ReadFramePose(const std::filesystem::path& path, Pose* pose);

// A line of a text file that holds something, trimmed, with its 1-based number in the file, so that a bad
// line can be named "<file>:<line>".
struct TextLine {
  int64_t number = 0;
  std::string text;
};
// The lines of a text file that hold something; blank lines and '#' comment lines are passed over (TUM's
// rgb.txt / depth.txt / groundtruth.txt, 7-Scenes' split files). A missing file is an error naming it.
std::vector<TextLine> ReadTextLines(const std::filesystem::path& path);
// The whitespace-separated tokens of `text`.
std::vector<std::string> SplitWhitespace(const std::string& text);
// Every token of `line` as a number; one that is not is an error naming `source` (e.g. "poses.txt entry 3").
// "nan" and "inf" are numbers here: the caller rejects them with its own reason.
std::vector<double> ParseLineNumbers(const std::string& line, const std::string& source);

// A recording folder's name, for sequence ids: its last component ("." and a trailing slash resolved).
std::string FolderName(const std::filesystem::path& dir);

// A K.txt file: the 3x3 intrinsics in pixels (9 numbers, row-major), as the folder reader and data.tum.k_file
// take it. Missing, unreadable, not 9 numbers, skewed or non-positive focal lengths: errors naming the file.
Intrinsics ReadKTxt(const std::filesystem::path& path);

// The union of the file stems of several per-frame folders' listings (e.g. a recording's depth/, color/ and
// pose/), sorted naturally: the candidate frames, so that a frame missing from one folder is a counted,
// noted skip rather than a frame that silently never existed.
std::vector<std::string> UnionOfStems(const std::vector<std::vector<std::filesystem::path>>& listings);

// True when a sorts before b in natural order ("2" < "10", "frame9" < "frame10").
bool NaturalLess(const std::string& a, const std::string& b);

// Regular files in `dir` whose extension (lower-cased, with the dot) is one of `extensions`, sorted
// naturally by file name. A missing folder is an error naming it.
std::vector<std::filesystem::path> ListFiles(const std::filesystem::path& dir,
                                             const std::vector<std::string>& extensions);
// Sub-folders of `dir`, sorted naturally.
std::vector<std::filesystem::path> ListDirectories(const std::filesystem::path& dir);

// Colour image (png or jpg) as CV_8UC3 in RGB order. 16-bit colour is scaled to 8 bits.
cv::Mat ReadRgbImage(const std::filesystem::path& path);
// ReadRgbImage of a colour image that must have the size `expected` of the depth map `expected_from`: a
// header that claims another size is an error naming both files before the pixels are decoded.
cv::Mat ReadRgbImageOfSize(const std::filesystem::path& path, cv::Size expected,
                           const std::filesystem::path& expected_from);

// A single-channel depth-like png (CV_16U, or CV_32S / CV_32F where the decoder gives those), undecoded
// values. 8-bit or multi-channel images are errors naming the file: depth needs 16 bits.
cv::Mat ReadDepthImage(const std::filesystem::path& path);

// ReadDepthImage converted to CV_32F metres: value / units_per_metre (0 stays 0 = invalid; negative or
// non-finite values are errors).
cv::Mat ReadDepthMetres(const std::filesystem::path& path, double units_per_metre);

// ReadDepthMetres of a depth png that must have the size of the colour image `rgb` (read from `rgb_path`):
// a size mismatch is an error naming both files.
cv::Mat ReadDepthMetresOfSize(const std::filesystem::path& path, double units_per_metre, const cv::Mat& rgb,
                              const std::filesystem::path& rgb_path);

// A single-channel validity map of any integer or float type (VOID: 0 / 256) as a CV_8U mask, 255 where > 0.
cv::Mat ReadValidityMask(const std::filesystem::path& path);

// Width and height from a png's IHDR header, without decoding the image (cheap enough for indexing).
cv::Size ReadPngSize(const std::filesystem::path& path);

// Throws naming both files unless the two images have the same size.
void CheckSameSize(const cv::Mat& a, const std::filesystem::path& a_path, const cv::Mat& b,
                   const std::filesystem::path& b_path);

// Throws naming `path` unless it is a regular file (`what` says which file it is, e.g. "colour image").
void CheckFileExists(const std::filesystem::path& path, const std::string& what);

// Lower-cased extension with the dot (".png").
std::string LowerExtension(const std::filesystem::path& path);

}  // namespace rayfusion
