// Helpers for the reader tests: writing small files in the datasets' exact formats, including a 16-bit
// grayscale png encoded the way PIL writes mode 'I;16' images (big-endian samples, no OpenCV involved).
#pragma once

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/crc32.h"
#include "core/error.h"
#include "geometry/pose.h"
#include "support/testing.h"

namespace rayfusion::testing {

namespace fs = std::filesystem;

// The default config reading dataset `name` (data.name) from `root` (data.root).
inline Config ReaderConfig(const std::string& name, const fs::path& root) {
  Config cfg = DefaultConfig();
  cfg.Set("data.name", name);
  cfg.Set("data.root", root.string());
  return cfg;
}

inline void WriteImage(const fs::path& path, const cv::Mat& image) {
  fs::create_directories(path.parent_path());
  ASSERT_TRUE(cv::imwrite(path.string(), image)) << path;
}

inline void WriteBytes(const fs::path& path, const std::string& bytes) { WriteFile(path, bytes); }

inline std::string ReadAllBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Keeps the first `keep_fraction` of a file's bytes (a download cut short).
inline void TruncateFile(const fs::path& path, double keep_fraction) {
  const std::string bytes = ReadAllBytes(path);
  WriteFile(path, bytes.substr(0, static_cast<size_t>(bytes.size() * keep_fraction)));
}

// A 4x4 (or 3x4) pose file, row-major.
inline void WritePoseFile(const fs::path& path, const Pose& pose, bool three_by_four = false) {
  const cv::Matx44d M = pose.Matrix();
  std::string text;
  for (int r = 0; r < (three_by_four ? 3 : 4); ++r) {
    for (int c = 0; c < 4; ++c) text += StrCat(M(r, c), c == 3 ? "\n" : " ");
  }
  WriteFile(path, text);
}

// A camera on a gentle path looking roughly along +z: rotation about y by angle_rad, position t.
inline Pose TestPose(double angle_rad, const cv::Vec3d& t) {
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  return Pose(cv::Matx33d(c, 0, s, 0, 1, 0, -s, 0, c), t);
}

// --- A minimal png encoder (stored deflate blocks) for 16-bit grayscale, as PIL writes 'I;16'. ---

inline void PutBe32(std::string& out, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<char>((v >> s) & 0xFF));
}

inline std::string PngChunk(const std::string& type, const std::string& data) {
  std::string chunk;
  PutBe32(chunk, static_cast<uint32_t>(data.size()));
  const std::string body = type + data;
  chunk += body;
  PutBe32(chunk, Crc32(body));
  return chunk;
}

// Writes `values` (CV_16UC1) as a 16-bit grayscale png whose samples are big-endian (the png standard,
// and what PIL writes for mode 'I;16'), with PIL's chunk layout: IHDR, one IDAT, IEND.
inline void WritePilStylePng16(const fs::path& path, const cv::Mat& values) {
  std::string raw;
  for (int v = 0; v < values.rows; ++v) {
    raw.push_back(0);  // filter type None
    for (int u = 0; u < values.cols; ++u) {
      const uint16_t x = values.at<uint16_t>(v, u);
      raw.push_back(static_cast<char>(x >> 8));
      raw.push_back(static_cast<char>(x & 0xFF));
    }
  }
  std::string z = {'\x78', '\x01'};
  for (size_t pos = 0; pos < raw.size() || pos == 0;) {
    const size_t len = std::min<size_t>(65535, raw.size() - pos);
    const bool last = pos + len >= raw.size();
    z.push_back(last ? 1 : 0);
    z.push_back(static_cast<char>(len & 0xFF));
    z.push_back(static_cast<char>(len >> 8));
    z.push_back(static_cast<char>(~len & 0xFF));
    z.push_back(static_cast<char>((~len >> 8) & 0xFF));
    z += raw.substr(pos, len);
    pos += len;
    if (last) break;
  }
  uint32_t a = 1, b = 0;
  for (unsigned char c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  PutBe32(z, (b << 16) | a);
  std::string ihdr;
  PutBe32(ihdr, static_cast<uint32_t>(values.cols));
  PutBe32(ihdr, static_cast<uint32_t>(values.rows));
  ihdr += std::string{'\x10', '\x00', '\x00', '\x00', '\x00'};  // 16-bit, grayscale, deflate, no interlace
  std::string png = "\x89PNG\r\n\x1a\n";
  png += PngChunk("IHDR", ihdr) + PngChunk("IDAT", z) + PngChunk("IEND", "");
  WriteFile(path, png);
}

// The bytes of a png whose IHDR claims `width` x `height` instead (the chunk's CRC recomputed, so only the size
// is wrong): a header a decoder would believe.
inline std::string WithPngSize(std::string png, uint32_t width, uint32_t height) {
  if (png.size() < 33 || png.compare(12, 4, "IHDR") != 0) return png;
  std::string size;
  PutBe32(size, width);
  PutBe32(size, height);
  png.replace(16, 8, size);
  std::string crc;
  PutBe32(crc, Crc32(png.substr(12, 17)));
  png.replace(29, 4, crc);
  return png;
}

// Expects `fn` to throw rayfusion::Error whose message contains every one of `parts`.
template <typename Fn>
void ExpectErrorContaining(Fn&& fn, const std::vector<std::string>& parts) {
  try {
    fn();
    ADD_FAILURE() << "expected rayfusion::Error containing '" << (parts.empty() ? "" : parts[0]) << "'";
  } catch (const Error& e) {
    const std::string what = e.what();
    for (const std::string& p : parts) EXPECT_NE(what.find(p), std::string::npos) << "'" << p << "' not in: " << what;
  }
}

// The notes one per line, for failure messages.
inline std::string Join(const std::vector<std::string>& notes) {
  std::string out;
  for (const std::string& n : notes) out += "\n  " + n;
  return out.empty() ? "(no notes)" : out;
}

// True when one of `notes` contains every one of `parts`.
inline bool HasNoteContaining(const std::vector<std::string>& notes, const std::vector<std::string>& parts) {
  for (const std::string& n : notes)
    if (std::all_of(parts.begin(), parts.end(), [&](const std::string& p) { return n.find(p) != std::string::npos; }))
      return true;
  return false;
}

// Pixels > 0 of a CV_32F map (0 for an empty map).
inline double CountNonZero32F(const cv::Mat& m) { return m.empty() ? 0 : cv::countNonZero(m > 0); }

}  // namespace rayfusion::testing
