// The `servodrift` command line: subcommands simulate, fit (and later serve,
// feed, backup). The binary's main() only calls RunCli.
#pragma once

namespace servodrift::server {

// Parses argv, runs the subcommand, returns the process exit code:
// 0 success, 1 usage error, 2 bad input data / fit failure.
int RunCli(int argc, char** argv);

}  // namespace servodrift::server
