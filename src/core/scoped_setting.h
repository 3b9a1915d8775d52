// ScopedSetting: sets a process-wide setting through its setter for a scope and restores the value its
// getter gave on exit (e.g. models/compute_precision.h's ComputePrecisionGuard, the precision for a test).
#pragma once

#include "core/non_copyable.h"

namespace rayfusion {

template <typename T, T (*Get)(), void (*Set)(T)>
class ScopedSetting : NonCopyable {
 public:
  explicit ScopedSetting(T value) : previous_(Get()) { Set(value); }
  ~ScopedSetting() { Set(previous_); }

 private:
  T previous_;
};

}  // namespace rayfusion
