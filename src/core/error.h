// Errors: every problem a user can cause (bad file, bad value, bad shape) is reported by throwing
// rayfusion::Error with a message that names the file or key and what is wrong.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace rayfusion {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace internal {
inline void StreamAll(std::ostringstream&) {}
template <typename T, typename... Rest>
void StreamAll(std::ostringstream& out, const T& first, const Rest&... rest) {
  out << first;
  StreamAll(out, rest...);
}
}  // namespace internal

// Concatenates the arguments with operator<< into one string.
template <typename... Args>
std::string StrCat(const Args&... args) {
  std::ostringstream out;
  internal::StreamAll(out, args...);
  return out.str();
}

// Throws rayfusion::Error with the concatenated message.
template <typename... Args>
[[noreturn]] void Fail(const Args&... args) {
  throw Error(StrCat(args...));
}

}  // namespace rayfusion

// Checks a condition that user input can violate; throws rayfusion::Error naming the problem.
#define RAYFUSION_CHECK(cond, ...)           \
  do {                                       \
    if (!(cond)) ::rayfusion::Fail(__VA_ARGS__); \
  } while (0)
