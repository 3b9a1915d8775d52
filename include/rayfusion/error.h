// rayfusion::Error: what every RayFusion call throws for a problem its caller can fix (a missing or foreign
// file, an empty image, a wrong type, a bad value), with a message that names the input and what is wrong.
// Installed as <rayfusion/error.h>; needs the C++ standard library only.
#pragma once

#include <stdexcept>

// The library's own layers define this same class in src/core/error.h (token for token, so one class under
// the one-definition rule: an error thrown deep inside the library reaches the caller as this type). That
// header defines RAYFUSION_CHECK; the API's implementation includes it first, and the guard keeps the one
// definition the translation unit has already seen.
#ifndef RAYFUSION_CHECK
namespace rayfusion {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace rayfusion
#endif
