#include "core/subprocess.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <map>
#include <thread>

#include "core/error.h"

extern char** environ;

namespace rayfusion {

std::string ExitStatus::Describe() const {
  if (signal != 0) return StrCat("killed by signal ", signal, " (", strsignal(signal), ")");
  return StrCat("exit code ", code);
}

Subprocess::Subprocess(const SubprocessOptions& options) {
  RAYFUSION_CHECK(!options.argv.empty(), "subprocess: no program given");
  const std::string& program = options.argv[0];
  RAYFUSION_CHECK(::access(program.c_str(), X_OK) == 0, "cannot start ", program, ": not an executable file");
  // Everything the child needs is built before fork: between fork and exec only async-signal-safe calls.
  std::map<std::string, std::string> env;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string kv = *e;
    const size_t eq = kv.find('=');
    if (eq != std::string::npos) env[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  for (const auto& [k, v] : options.env) env[k] = v;
  std::vector<std::string> env_strings;
  for (const auto& [k, v] : env) env_strings.push_back(k + "=" + v);
  std::vector<char*> envp, argv;
  for (auto& s : env_strings) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::vector<std::string> args = options.argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  int out_fd = -1;
  if (!options.output_path.empty()) {
    out_fd = ::open(options.output_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    RAYFUSION_CHECK(out_fd >= 0, "cannot open ", options.output_path, " for a child's output: ", std::strerror(errno));
  }
  const pid_t parent = ::getpid();
  pid_ = ::fork();
  if (pid_ == 0) {
    if (options.die_with_parent) {
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (::getppid() != parent) ::_exit(127);  // the parent died before prctl took effect
    }
    if (options.address_space_limit_bytes > 0) {
      const rlimit limit{options.address_space_limit_bytes, options.address_space_limit_bytes};
      if (::setrlimit(RLIMIT_AS, &limit) != 0) ::_exit(127);
    }
    if (out_fd >= 0) {
      ::dup2(out_fd, STDOUT_FILENO);
      ::dup2(out_fd, STDERR_FILENO);
    }
    ::execve(argv[0], argv.data(), envp.data());
    ::_exit(127);
  }
  const int fork_errno = errno;
  if (out_fd >= 0) ::close(out_fd);
  RAYFUSION_CHECK(pid_ > 0, "cannot start ", program, ": fork failed: ", std::strerror(fork_errno));
}

Subprocess::~Subprocess() {
  if (pid_ > 0 && !status_) {
    ::kill(pid_, SIGKILL);
    WaitFor(-1);
  }
}

std::optional<ExitStatus> Subprocess::Poll() {
  if (status_ || pid_ <= 0) return status_;
  int raw = 0;
  pid_t r;
  do {
    r = ::waitpid(pid_, &raw, WNOHANG);
  } while (r < 0 && errno == EINTR);
  if (r == 0) return std::nullopt;
  RAYFUSION_CHECK(r == pid_, "waitpid(", pid_, ") failed: ", std::strerror(errno));
  ExitStatus s;
  if (WIFSIGNALED(raw)) s.signal = WTERMSIG(raw);
  else s.code = WEXITSTATUS(raw);
  status_ = s;
  return status_;
}

std::optional<ExitStatus> Subprocess::WaitFor(double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (true) {
    if (auto s = Poll()) return s;
    if (timeout_s >= 0 && std::chrono::steady_clock::now() >= deadline) return std::nullopt;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

void Subprocess::Signal(int sig) {
  if (pid_ > 0 && !status_) ::kill(pid_, sig);
}

std::string SelfExecutablePath() { return std::filesystem::read_symlink("/proc/self/exe").string(); }

}  // namespace rayfusion
