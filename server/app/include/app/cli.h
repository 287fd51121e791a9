// The `servodrift` command line: subcommands simulate (with --live: stream to
// a server), fit, compare, serve, feed (and later backup). The binary's main()
// only calls RunCli.
#pragma once

namespace servodrift::server {

// Parses argv, runs the subcommand, returns the process exit code:
// 0 success, 1 usage error, 2 bad input data / fit failure; feed and
// simulate --live: 2 also when the server is unreachable or refuses the hello,
// 3 when lines were rejected (client/feed.h, kFeedExit*).
int RunCli(int argc, char** argv);

}  // namespace servodrift::server
