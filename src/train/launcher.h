// `rayfusion train --nproc N` on one machine: starts N copies of this binary as ranks 0..N-1 on
// 127.0.0.1 (RANK / WORLD_SIZE / LOCAL_RANK / LOCAL_WORLD_SIZE / MASTER_ADDR / MASTER_PORT in their
// environment, as torchrun sets them) and waits for all of them. The ranks find each other and detect
// each other's failures themselves (train/distributed.h); the launcher only reports.
#pragma once

#include <string>
#include <vector>

namespace rayfusion {

struct LocalLaunchOptions {
  int nproc = 2;                  // ranks to start
  std::string program;            // the binary each rank runs; empty = this one
  std::vector<std::string> args;  // its arguments (without the program)
  int master_port = 0;            // rank 0's store port; 0 = a free port on 127.0.0.1
  double grace_s = 60.0;          // seconds the other ranks get to exit by themselves after one fails
};

// Runs the ranks to the end. Throws rayfusion::Error naming the first rank that failed and how (exit code
// or signal); the others are killed if they are still running after grace_s.
void LaunchLocalRanks(const LocalLaunchOptions& options);

// A TCP port on 127.0.0.1 that nothing listens on right now.
int FreeLocalTcpPort();

}  // namespace rayfusion
