// NonCopyable: the base of the classes that own something a copy must not share (a file, a process, a
// thread, a process-wide setting held for a scope). Deriving from it (privately) deletes the copy
// constructor and assignment, which each such class otherwise declared deleted itself; as with those
// declarations, no move is declared either.
#pragma once

namespace rayfusion {

class NonCopyable {
 public:
  NonCopyable(const NonCopyable&) = delete;
  NonCopyable& operator=(const NonCopyable&) = delete;

 protected:
  NonCopyable() = default;
  ~NonCopyable() = default;
};

}  // namespace rayfusion
