#include "train/launcher.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <memory>
#include <optional>
#include <thread>

#include "core/error.h"
#include "core/subprocess.h"

namespace rayfusion {

int FreeLocalTcpPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  RAYFUSION_CHECK(fd >= 0, "cannot open a socket to find a free port: ", std::strerror(errno));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;  // the kernel picks a free one
  socklen_t len = sizeof(addr);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0;
  const int bind_errno = errno;
  ::close(fd);
  RAYFUSION_CHECK(ok, "cannot find a free TCP port on 127.0.0.1: ", std::strerror(bind_errno));
  return ntohs(addr.sin_port);
}

void LaunchLocalRanks(const LocalLaunchOptions& options) {
  RAYFUSION_CHECK(options.nproc >= 1, "--nproc must be >= 1, got ", options.nproc);
  const int port = options.master_port > 0 ? options.master_port : FreeLocalTcpPort();
  SubprocessOptions child;
  child.argv.push_back(options.program.empty() ? SelfExecutablePath() : options.program);
  child.argv.insert(child.argv.end(), options.args.begin(), options.args.end());
  std::vector<std::unique_ptr<Subprocess>> ranks;
  for (int r = 0; r < options.nproc; ++r) {
    child.env = {{"RANK", std::to_string(r)},           {"WORLD_SIZE", std::to_string(options.nproc)},
                 {"LOCAL_RANK", std::to_string(r)},     {"LOCAL_WORLD_SIZE", std::to_string(options.nproc)},
                 {"MASTER_ADDR", "127.0.0.1"},          {"MASTER_PORT", std::to_string(port)}};
    ranks.push_back(std::make_unique<Subprocess>(child));
  }
  spdlog::info("launched {} ranks on 127.0.0.1:{} (pids {}{})", options.nproc, port, ranks.front()->pid(),
               options.nproc > 1 ? StrCat("..", ranks.back()->pid()) : "");

  // Wait for all; failures are reported in the order they were seen (the first is usually the cause).
  std::vector<std::string> failures;
  std::optional<std::chrono::steady_clock::time_point> deadline;
  std::vector<bool> done(options.nproc, false);
  while (true) {
    bool running = false;
    for (int r = 0; r < options.nproc; ++r) {
      if (done[r]) continue;
      const auto status = ranks[r]->Poll();
      if (!status) {
        running = true;
        continue;
      }
      done[r] = true;
      if (status->ok()) continue;
      failures.push_back(StrCat("rank ", r, ": ", status->Describe()));
      if (!deadline) deadline = std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                             std::chrono::duration<double>(options.grace_s));
    }
    if (!running) break;
    if (deadline && std::chrono::steady_clock::now() >= *deadline) {
      for (int r = 0; r < options.nproc; ++r) {
        if (done[r]) continue;
        ranks[r]->Signal(SIGKILL);
        ranks[r]->WaitFor(-1);
        failures.push_back(StrCat("rank ", r, ": still running ", options.grace_s, " s later, killed"));
      }
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (failures.empty()) return;
  std::string list;
  for (const auto& f : failures) list += (list.empty() ? "" : "; ") + f;
  Fail("distributed training with ", options.nproc, " ranks failed: ", list, " (see the ranks' messages above)");
}

}  // namespace rayfusion
