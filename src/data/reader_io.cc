#include "data/reader_io.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/data_options.h"

namespace rayfusion {

namespace fs = std::filesystem;

std::string SplitKey(Split split) { return StrCat("data.", SplitName(split), "_split"); }

std::string FramesKey(Split split) { return StrCat("data.", SplitName(split), "_frames"); }

ReaderOptions ReaderOptions::FromConfig(const Config& cfg, Split split) {
  const DataOptions data = ReadOptions<DataOptions>(cfg);
  ReaderOptions o;
  o.root = data.root;
  o.split_key = SplitKey(split);
  o.split_name = split == Split::kTrain ? data.train_split : split == Split::kVal ? data.val_split : data.test_split;
  o.frame_step = data.frame_step;
  o.max_frames_per_sequence = data.max_frames_per_sequence;
  o.max_sequences = data.max_sequences;
  o.bad_frame_is_error = data.bad_frame_policy == "error";
  const std::string range_key = FramesKey(split);
  const std::vector<int64_t>& range =
      split == Split::kTrain ? data.train_frames : split == Split::kVal ? data.val_frames : data.test_frames;
  RAYFUSION_CHECK(range.size() == 2 && range[0] >= 0 && (range[1] == 0 || range[1] > range[0]), range_key,
                  ": expected [first, end] with 0 <= first < end (end 0 = to the last frame), got ", range.size(),
                  " values", range.size() == 2 ? " [" + std::to_string(range[0]) + ", " + std::to_string(range[1]) + "]" : "");
  o.first_frame = range[0];
  o.end_frame = range[1];
  RAYFUSION_CHECK(!o.root.empty(), "data.root is empty: set it to the dataset folder");
  return o;
}

FrameSelection SelectFrames(int64_t num_candidates, const ReaderOptions& options,
                            const std::function<std::string(int64_t)>& why_invalid) {
  FrameSelection selection;
  const int64_t step = std::max<int64_t>(1, options.frame_step);
  const int64_t end = options.end_frame > 0 ? std::min(options.end_frame, num_candidates) : num_candidates;
  for (int64_t i = options.first_frame; i < end; i += step) {
    if (options.max_frames_per_sequence > 0 &&
        static_cast<int64_t>(selection.kept.size()) >= options.max_frames_per_sequence)
      break;
    const std::string why = why_invalid(i);
    if (why.empty()) {
      selection.kept.push_back(i);
      continue;
    }
    RAYFUSION_CHECK(!options.bad_frame_is_error, why, " (data.bad_frame_policy=error; use skip to drop such frames)");
    if (selection.num_skipped < FrameSelection::kMaxWarnedSkips) spdlog::warn("skipping frame: {}", why);
    if (selection.skip_reasons.size() < FrameSelection::kMaxListedSkips) selection.skip_reasons.push_back(why);
    ++selection.num_skipped;
  }
  return selection;
}

std::string SkippedFramesNote(const std::string& where, const FrameSelection& selection) {
  if (selection.num_skipped == 0) return std::string();
  std::string note = StrCat(where, ": skipped ", selection.num_skipped, selection.num_skipped == 1 ? " frame: " : " frames: ");
  for (size_t k = 0; k < selection.skip_reasons.size(); ++k) note += (k > 0 ? "; " : "") + selection.skip_reasons[k];
  const int64_t unlisted = selection.num_skipped - static_cast<int64_t>(selection.skip_reasons.size());
  if (unlisted > 0) note += StrCat("; and ", unlisted, " more");
  return note;
}

std::string WhatWasLeftOut(const std::vector<std::string>& notes) {
  if (notes.empty()) return std::string();
  std::string out = " (";
  for (size_t i = 0; i < notes.size() && i < 3; ++i) out += (i ? "; " : "") + notes[i];
  if (notes.size() > 3) out += StrCat("; and ", notes.size() - 3, " more notes");
  return out + ")";
}

std::string WhyMissing(const fs::path& path, const std::string& what) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (fs::is_regular_file(status)) return std::string();
  if (fs::exists(status)) return StrCat(path.string(), ": ", what, " is not a file");
  return StrCat(path.string(), ": ", what, " does not exist");
}

std::string ReadFrameNumbers(const fs::path& path, const std::string& what, std::vector<double>* values) {
  const std::string missing = WhyMissing(path, what);
  if (!missing.empty()) return missing;
  try {
    *values = ReadNumbers(path);
  } catch (const Error& e) {
    return e.what();  // names the file: unreadable, or a token that is not a number
  }
  return std::string();
}

std::string ReadFramePose(const fs::path& path, Pose* pose) {
  std::vector<double> values;
  const std::string unreadable = ReadFrameNumbers(path, "pose file", &values);
  if (!unreadable.empty()) return unreadable;
  std::string why;
  if (!Pose::IsValidMatrix(values, 1e-3, &why)) return StrCat(path.string(), ": invalid pose: ", why);
  *pose = Pose::FromNumbers(values, path.string());
  return std::string();
}

std::vector<TextLine> ReadTextLines(const fs::path& path) {
  CheckFileExists(path, "text file");
  std::istringstream in(ReadTextFile(path));
  std::vector<TextLine> lines;
  std::string line;
  for (int64_t number = 1; std::getline(in, line); ++number) {
    const size_t first = line.find_first_not_of(" \t\r\n");
    if (first == std::string::npos || line[first] == '#') continue;
    lines.push_back(TextLine{number, line.substr(first, line.find_last_not_of(" \t\r\n") + 1 - first)});
  }
  return lines;
}

std::vector<std::string> SplitWhitespace(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> tokens;
  for (std::string token; in >> token;) tokens.push_back(token);
  return tokens;
}

std::vector<double> ParseLineNumbers(const std::string& line, const std::string& source) {
  std::vector<double> out;
  for (const std::string& token : SplitWhitespace(line)) {
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    RAYFUSION_CHECK(end == token.c_str() + token.size(), source, ": '", token, "' is not a number");
    out.push_back(v);
  }
  return out;
}

std::string FolderName(const fs::path& dir) {
  const fs::path normal = dir.lexically_normal();
  std::string name = normal.filename().string();
  if (name.empty() || name == ".") name = normal.parent_path().filename().string();
  if (name.empty() || name == ".") name = fs::absolute(dir).lexically_normal().filename().string();
  return name.empty() ? "recording" : name;
}

Intrinsics ReadKTxt(const fs::path& path) {
  CheckFileExists(path, "intrinsics file (3x3 K in pixels)");
  return Intrinsics::FromNumbers(ReadNumbers(path, 9), path.string());
}

std::vector<std::string> UnionOfStems(const std::vector<std::vector<fs::path>>& listings) {
  std::set<std::string> stems;
  for (const auto& listing : listings)
    for (const fs::path& p : listing) stems.insert(p.stem().string());
  std::vector<std::string> sorted(stems.begin(), stems.end());
  std::sort(sorted.begin(), sorted.end(), NaturalLess);
  return sorted;
}

bool NaturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) && std::isdigit(static_cast<unsigned char>(b[j]))) {
      // Compare the digit runs as numbers: skip leading zeros, then longer is larger, then lexicographic.
      size_t ia = i, jb = j;
      while (ia < a.size() && a[ia] == '0') ++ia;
      while (jb < b.size() && b[jb] == '0') ++jb;
      size_t ea = ia, eb = jb;
      while (ea < a.size() && std::isdigit(static_cast<unsigned char>(a[ea]))) ++ea;
      while (eb < b.size() && std::isdigit(static_cast<unsigned char>(b[eb]))) ++eb;
      if (ea - ia != eb - jb) return ea - ia < eb - jb;
      const int c = a.compare(ia, ea - ia, b, jb, eb - jb);
      if (c != 0) return c < 0;
      // Same number: fewer leading zeros first, so "1" < "01" and the order stays strict.
      if (ea - i != eb - j) return ea - i < eb - j;
      i = ea;
      j = eb;
    } else {
      if (a[i] != b[j]) return static_cast<unsigned char>(a[i]) < static_cast<unsigned char>(b[j]);
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

std::string LowerExtension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

std::vector<fs::path> ListFiles(const fs::path& dir, const std::vector<std::string>& extensions) {
  RAYFUSION_CHECK(fs::is_directory(dir), dir.string(), ": folder does not exist");
  std::vector<fs::path> files;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file()) continue;
    const std::string ext = LowerExtension(it->path());
    if (std::find(extensions.begin(), extensions.end(), ext) != extensions.end()) files.push_back(it->path());
  }
  RAYFUSION_CHECK(!ec, dir.string(), ": cannot list folder: ", ec.message());
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) { return NaturalLess(a.filename().string(), b.filename().string()); });
  return files;
}

std::vector<fs::path> ListDirectories(const fs::path& dir) {
  RAYFUSION_CHECK(fs::is_directory(dir), dir.string(), ": folder does not exist");
  std::vector<fs::path> dirs;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
    if (it->is_directory()) dirs.push_back(it->path());
  RAYFUSION_CHECK(!ec, dir.string(), ": cannot list folder: ", ec.message());
  std::sort(dirs.begin(), dirs.end(),
            [](const fs::path& a, const fs::path& b) { return NaturalLess(a.filename().string(), b.filename().string()); });
  return dirs;
}

void CheckFileExists(const fs::path& path, const std::string& what) {
  RAYFUSION_CHECK(fs::is_regular_file(path), path.string(), ": ", what, " does not exist");
}

namespace {

std::vector<uchar> ReadBytes(const fs::path& path, const std::string& what) {
  CheckFileExists(path, what);
  std::ifstream in(path, std::ios::binary);
  RAYFUSION_CHECK(in.good(), path.string(), ": cannot open ", what, " for reading");
  std::vector<uchar> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  RAYFUSION_CHECK(!bytes.empty(), path.string(), ": ", what, " is empty");
  return bytes;
}

constexpr uchar kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

bool IsPng(const std::vector<uchar>& b) { return b.size() >= 8 && std::equal(kPngSignature, kPngSignature + 8, b.begin()); }
bool IsJpeg(const std::vector<uchar>& b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF; }

// The largest image the readers decode. A header claiming more (a corrupt or hostile file) is refused before
// the decoder allocates its pixels: OpenCV's own limit (2^30 pixels) would still let a 30000 x 30000 header
// allocate gigabytes.
constexpr int64_t kMaxImageSide = int64_t{1} << 15;     // 32768 pixels
constexpr int64_t kMaxImagePixels = int64_t{1} << 27;   // 134 M pixels, e.g. 16384 x 8192

int64_t Be16(const uchar* p) { return (int64_t{p[0]} << 8) | p[1]; }
int64_t Be32(const uchar* p) { return (int64_t{p[0]} << 24) | (int64_t{p[1]} << 16) | (int64_t{p[2]} << 8) | p[3]; }

// Width and height that a png's IHDR or a jpeg's SOF segment claims; (-1, -1) when the header does not say
// (the decoder then refuses the file itself).
std::pair<int64_t, int64_t> ClaimedSize(const std::vector<uchar>& b) {
  if (IsPng(b)) {
    if (b.size() < 24 || !std::equal(b.begin() + 12, b.begin() + 16, reinterpret_cast<const uchar*>("IHDR"))) return {-1, -1};
    return {Be32(&b[16]), Be32(&b[20])};
  }
  if (IsJpeg(b)) {
    size_t i = 2;
    while (i + 4 <= b.size() && b[i] == 0xFF) {
      const uchar marker = b[i + 1];
      if (marker == 0xFF) {  // fill byte
        ++i;
        continue;
      }
      if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD8)) {  // markers without a length
        i += 2;
        continue;
      }
      // SOF0..SOF15 (not DHT C4, JPG C8, DAC CC): length, precision, height, width.
      if (marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC)
        return i + 9 <= b.size() ? std::pair<int64_t, int64_t>{Be16(&b[i + 7]), Be16(&b[i + 5])} : std::pair<int64_t, int64_t>{-1, -1};
      if (marker == 0xDA) break;  // scan data before any frame header
      i += 2 + static_cast<size_t>(Be16(&b[i + 2]));
    }
  }
  return {-1, -1};
}

void CheckClaimedSize(int64_t w, int64_t h, const fs::path& path, const std::string& what) {
  RAYFUSION_CHECK(w > 0 && h > 0 && w <= kMaxImageSide && h <= kMaxImageSide && w * h <= kMaxImagePixels, path.string(),
                  ": ", what, " header claims ", w, " x ", h, " pixels; refused before decoding (corrupt header? the limit is ",
                  kMaxImageSide, " pixels a side and ", kMaxImagePixels, " pixels)");
}

// Decoders fill the missing rows of a truncated jpeg with grey (a warning only) and some libpng paths do
// the same, which would be a silent wrong answer; so check that the file ends as its format requires.
void CheckComplete(const std::vector<uchar>& b, const fs::path& path, const std::string& what) {
  if (IsPng(b)) {
    static const uchar kIend[8] = {0, 0, 0, 0, 'I', 'E', 'N', 'D'};
    const bool ok = b.size() >= 8 + 12 && std::equal(kIend, kIend + 8, b.end() - 12);
    RAYFUSION_CHECK(ok, path.string(), ": ", what, " is truncated or corrupt (png without its IEND chunk)");
  } else if (IsJpeg(b)) {
    size_t end = b.size();
    while (end > 2 && b[end - 1] == 0) --end;  // some writers pad after the end-of-image marker
    const bool ok = end >= 4 && b[end - 2] == 0xFF && b[end - 1] == 0xD9;
    RAYFUSION_CHECK(ok, path.string(), ": ", what, " is truncated or corrupt (jpeg without its end-of-image marker)");
  }
}

cv::Mat Decode(const std::vector<uchar>& bytes, int flags, const fs::path& path, const std::string& what) {
  CheckComplete(bytes, path, what);
  const auto [claimed_w, claimed_h] = ClaimedSize(bytes);
  if (claimed_w >= 0) CheckClaimedSize(claimed_w, claimed_h, path, what);
  cv::Mat image;
  try {
    image = cv::imdecode(bytes, flags);
  } catch (const cv::Exception& e) {
    Fail(path.string(), ": cannot decode ", what, ": ", e.what());
  }
  RAYFUSION_CHECK(!image.empty(), path.string(), ": cannot decode ", what, " (not an image, or corrupt)");
  return image;
}

const char* DepthName(int depth) {
  switch (depth) {
    case CV_8U: return "8-bit unsigned";
    case CV_8S: return "8-bit signed";
    case CV_16U: return "16-bit unsigned";
    case CV_16S: return "16-bit signed";
    case CV_32S: return "32-bit integer";
    case CV_32F: return "32-bit float";
    case CV_64F: return "64-bit float";
    default: return "unknown";
  }
}

}  // namespace

namespace {

cv::Mat DecodeRgb(const std::vector<uchar>& bytes, const fs::path& path) {
  const cv::Mat bgr = Decode(bytes, cv::IMREAD_COLOR, path, "colour image");
  RAYFUSION_CHECK(bgr.type() == CV_8UC3, path.string(), ": colour image decoded to an unexpected type");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

}  // namespace

cv::Mat ReadRgbImage(const fs::path& path) { return DecodeRgb(ReadBytes(path, "colour image"), path); }

cv::Mat ReadRgbImageOfSize(const fs::path& path, cv::Size expected, const fs::path& expected_from) {
  const std::vector<uchar> bytes = ReadBytes(path, "colour image");
  // Checked on the header, so that a colour image far larger than its depth map (a 8000 x 6000 photo in a
  // 640 x 480 recording) costs its file's bytes, not its decoded pixels.
  const auto [claimed_w, claimed_h] = ClaimedSize(bytes);
  RAYFUSION_CHECK(claimed_w < 0 || (claimed_w == expected.width && claimed_h == expected.height), path.string(),
                  " is ", claimed_w, "x", claimed_h, " (its header) but ", expected_from.string(), " is ",
                  expected.width, "x", expected.height, ": they must have the same size (refused before decoding)");
  cv::Mat rgb = DecodeRgb(bytes, path);
  RAYFUSION_CHECK(rgb.size() == expected, path.string(), " is ", rgb.cols, "x", rgb.rows, " but ",
                  expected_from.string(), " is ", expected.width, "x", expected.height, ": they must have the same size");
  return rgb;
}

cv::Mat ReadDepthImage(const fs::path& path) {
  const cv::Mat raw = Decode(ReadBytes(path, "depth image"), cv::IMREAD_UNCHANGED, path, "depth image");
  RAYFUSION_CHECK(raw.channels() == 1, path.string(), ": depth image has ", raw.channels(),
                  " channels; depth must be a single-channel 16-bit png");
  const int depth = raw.depth();
  RAYFUSION_CHECK(depth == CV_16U || depth == CV_32S || depth == CV_32F, path.string(), ": depth image is ",
                  DepthName(depth), "; depth must be a 16-bit png (or 32-bit single-channel)");
  return raw;
}

cv::Mat ReadDepthMetres(const fs::path& path, double units_per_metre) {
  const cv::Mat raw = ReadDepthImage(path);
  cv::Mat metres;
  raw.convertTo(metres, CV_32F, 1.0 / units_per_metre);
  if (raw.depth() != CV_16U) {
    // Signed and float encodings can hold values no depth may take.
    for (int v = 0; v < metres.rows; ++v) {
      const float* row = metres.ptr<float>(v);
      for (int u = 0; u < metres.cols; ++u)
        RAYFUSION_CHECK(std::isfinite(row[u]) && row[u] >= 0.0f, path.string(), ": depth at pixel (", u, ", ", v,
                        ") is ", row[u], "; depth must be finite and >= 0 (0 = invalid)");
    }
  }
  return metres;
}

cv::Mat ReadDepthMetresOfSize(const fs::path& path, double units_per_metre, const cv::Mat& rgb, const fs::path& rgb_path) {
  cv::Mat metres = ReadDepthMetres(path, units_per_metre);
  CheckSameSize(rgb, rgb_path, metres, path);
  return metres;
}

cv::Mat ReadValidityMask(const fs::path& path) {
  const cv::Mat raw = Decode(ReadBytes(path, "validity map"), cv::IMREAD_UNCHANGED, path, "validity map");
  RAYFUSION_CHECK(raw.channels() == 1, path.string(), ": validity map has ", raw.channels(),
                  " channels; it must be single-channel (0 = no sample)");
  cv::Mat as_float, mask;
  raw.convertTo(as_float, CV_32F);
  cv::compare(as_float, 0.0, mask, cv::CMP_GT);
  return mask;
}

cv::Size ReadPngSize(const fs::path& path) {
  CheckFileExists(path, "png");
  std::ifstream in(path, std::ios::binary);
  uchar header[24] = {};
  in.read(reinterpret_cast<char*>(header), sizeof(header));
  const bool ok = in.gcount() == 24 && std::equal(kPngSignature, kPngSignature + 8, header) &&
                  std::equal(header + 12, header + 16, reinterpret_cast<const uchar*>("IHDR"));
  RAYFUSION_CHECK(ok, path.string(), ": not a png file (bad signature or header)");
  const int64_t w = Be32(header + 16), h = Be32(header + 20);
  CheckClaimedSize(w, h, path, "png");
  return cv::Size(static_cast<int>(w), static_cast<int>(h));
}

void CheckSameSize(const cv::Mat& a, const fs::path& a_path, const cv::Mat& b, const fs::path& b_path) {
  RAYFUSION_CHECK(a.size() == b.size(), b_path.string(), " is ", b.cols, "x", b.rows, " but ", a_path.string(),
                  " is ", a.cols, "x", a.rows, ": they must have the same size");
}

}  // namespace rayfusion
