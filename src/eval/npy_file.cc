#include "eval/npy_file.h"

#include <cstring>
#include <regex>
#include <string>

#include "core/error.h"
#include "core/file_util.h"

namespace rayfusion {

namespace {
const char kMagic[] = "\x93NUMPY";  // 6 bytes, then major / minor version
constexpr size_t kMagicSize = 6;
static_assert(sizeof(float) == 4, "npy '<f4' needs 32-bit floats");
}  // namespace

void WriteNpyFloat32(const std::filesystem::path& path, const cv::Mat& map) {
  RAYFUSION_CHECK(map.type() == CV_32F && map.dims == 2, path.string(), ": an .npy map must be H x W CV_32F");
  std::string header = StrCat("{'descr': '<f4', 'fortran_order': False, 'shape': (", map.rows, ", ", map.cols, "), }");
  // Magic (6) + version (2) + length (2) + header, padded with spaces to a multiple of 64 and ending in '\n'.
  const size_t unpadded = kMagicSize + 4 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header += '\n';
  std::string content(kMagic, kMagicSize);
  content += '\x01';
  content += '\x00';
  content += static_cast<char>(header.size() & 0xff);
  content += static_cast<char>((header.size() >> 8) & 0xff);
  content += header;
  const cv::Mat dense = map.isContinuous() ? map : map.clone();
  content.append(reinterpret_cast<const char*>(dense.ptr<float>()), dense.total() * sizeof(float));
  AtomicWriteFile(path, content);
}

cv::Mat ReadNpyFloat32(const std::filesystem::path& path) {
  const std::string content = ReadTextFile(path);
  RAYFUSION_CHECK(content.size() >= kMagicSize + 4 && content.compare(0, kMagicSize, kMagic, kMagicSize) == 0, path.string(),
                  ": not an .npy file");
  RAYFUSION_CHECK(content[kMagicSize] == '\x01', path.string(), ": .npy format version ", int(content[kMagicSize]),
                  " is not supported (only 1.0)");
  const size_t header_size = static_cast<unsigned char>(content[kMagicSize + 2]) |
                             (static_cast<size_t>(static_cast<unsigned char>(content[kMagicSize + 3])) << 8);
  const size_t data_offset = kMagicSize + 4 + header_size;
  RAYFUSION_CHECK(content.size() >= data_offset, path.string(), ": truncated .npy header");
  const std::string header = content.substr(kMagicSize + 4, header_size);
  std::smatch m;
  RAYFUSION_CHECK(std::regex_search(header, m, std::regex(R"('descr':\s*'<f4')")), path.string(),
                  ": .npy dtype is not little-endian float32 ('<f4'): ", header);
  RAYFUSION_CHECK(std::regex_search(header, m, std::regex(R"('fortran_order':\s*False)")), path.string(),
                  ": .npy is in Fortran order: ", header);
  RAYFUSION_CHECK(std::regex_search(header, m, std::regex(R"('shape':\s*\((\d+),\s*(\d+)\))")), path.string(),
                  ": .npy is not a 2-D array: ", header);
  const int rows = std::stoi(m[1]), cols = std::stoi(m[2]);
  const size_t bytes = static_cast<size_t>(rows) * cols * sizeof(float);
  RAYFUSION_CHECK(content.size() - data_offset == bytes, path.string(), ": .npy holds ", content.size() - data_offset,
                  " data bytes, a ", rows, " x ", cols, " float32 map needs ", bytes, " (truncated?)");
  cv::Mat map(rows, cols, CV_32F);
  if (bytes > 0) std::memcpy(map.ptr<float>(), content.data() + data_offset, bytes);
  return map;
}

}  // namespace rayfusion
