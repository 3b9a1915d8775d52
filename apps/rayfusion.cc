// The one `rayfusion` binary: every subcommand lives in src/cli.
#include "cli/command.h"

int main(int argc, char** argv) { return rayfusion::cli::RunCli(argc, argv); }
