// Child processes: start a program with extra environment variables and its output sent to a file,
// poll or wait for it with a timeout, signal it. Used by `rayfusion train --nproc N` (one child per rank)
// and by tests that run the real binary (and kill it).
#pragma once

#include <sys/types.h>

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/non_copyable.h"

namespace rayfusion {

struct SubprocessOptions {
  std::vector<std::string> argv;  // argv[0] is the program's path (not searched in PATH)
  std::vector<std::pair<std::string, std::string>> env;  // set in the child, on top of this process's environment
  std::string output_path;        // stdout and stderr appended to this file; empty = inherit ours
  bool die_with_parent = true;    // the child gets SIGKILL when this process dies (even by kill -9)
  uint64_t address_space_limit_bytes = 0;  // RLIMIT_AS of the child (its memory bound); 0 = inherited
};

struct ExitStatus {
  int code = 0;    // exit code when the child exited
  int signal = 0;  // the signal that killed it, 0 when it exited
  bool ok() const { return signal == 0 && code == 0; }
  std::string Describe() const;  // "exit code 1" / "killed by signal 9 (Killed)"
};

class Subprocess : NonCopyable {
 public:
  // Starts the child; throws rayfusion::Error naming the program when it cannot be started.
  explicit Subprocess(const SubprocessOptions& options);
  ~Subprocess();  // a child still running gets SIGKILL and is reaped

  pid_t pid() const { return pid_; }
  // The exit status once the child has ended; nullopt while it runs (does not block).
  std::optional<ExitStatus> Poll();
  // Waits up to `timeout_s` seconds (< 0 = forever); nullopt when it still runs then.
  std::optional<ExitStatus> WaitFor(double timeout_s);
  // Sends `sig` (no-op once the child has been reaped).
  void Signal(int sig);

 private:
  pid_t pid_ = -1;
  std::optional<ExitStatus> status_;
};

// This program's own path (/proc/self/exe), to start more copies of it.
std::string SelfExecutablePath();

}  // namespace rayfusion
