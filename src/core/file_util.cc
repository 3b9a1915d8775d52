#include "core/file_util.h"

#include <cmath>
#include <fstream>
#include <sstream>
#include <system_error>

#include "core/error.h"

namespace rayfusion {

namespace fs = std::filesystem;

std::string ReadTextFile(const fs::path& path) {
  RAYFUSION_CHECK(fs::exists(path), path.string(), ": file does not exist");
  std::ifstream in(path, std::ios::binary);
  RAYFUSION_CHECK(in.good(), path.string(), ": cannot open for reading");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

std::vector<double> ReadNumbers(const fs::path& path, int expected_count) {
  std::istringstream in(ReadTextFile(path));
  std::vector<double> values;
  std::string token;
  while (in >> token) {
    try {
      size_t used = 0;
      const double v = std::stod(token, &used);
      RAYFUSION_CHECK(used == token.size(), path.string(), ": '", token, "' is not a number");
      values.push_back(v);
    } catch (const std::invalid_argument&) {
      Fail(path.string(), ": '", token, "' is not a number");
    } catch (const std::out_of_range&) {
      // stod throws for inf/nan spellings it cannot represent; keep them so callers can validate.
      values.push_back(token[0] == '-' ? -HUGE_VAL : HUGE_VAL);
    }
  }
  if (expected_count >= 0) {
    RAYFUSION_CHECK(static_cast<int>(values.size()) == expected_count, path.string(), ": expected ",
                    expected_count, " numbers, found ", values.size());
  }
  return values;
}

std::vector<std::string> ReadLines(const fs::path& path) {
  std::istringstream in(ReadTextFile(path));
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    const auto begin = line.find_first_not_of(" \t\r\n");
    if (begin == std::string::npos) continue;
    const auto end = line.find_last_not_of(" \t\r\n");
    line = line.substr(begin, end - begin + 1);
    if (line[0] == '#') continue;
    lines.push_back(line);
  }
  return lines;
}

void EnsureDirectory(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  RAYFUSION_CHECK(!ec && fs::is_directory(dir), "cannot create directory ", dir.string(), ": ",
                  ec ? ec.message() : "not a directory");
}

}  // namespace rayfusion
