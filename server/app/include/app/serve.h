// `servodrift serve`: the live service. Opens the database
// (applying migrations), starts the ingest writer, the API and the HTTP
// server, logs one line with the bound addresses
//   listening http=127.0.0.1:PORT ingest=off
// (so scripts and tests can ask for port 0), runs until SIGTERM or SIGINT,
// then drains: stop accepting, finish the requests received, commit every
// queued write, exit 0.
#pragma once

#include <memory>

#include "app/config.h"

namespace CLI {
class App;
}

namespace servodrift::server {

// Runs the service with the settings of LoadConfig(flags, ProcessEnv()).
// Returns the exit code: 0 after a clean shutdown, 1 for a configuration
// error, 2 when the database cannot be opened or an address cannot be bound.
// Blocks the calling thread; installs SIGINT/SIGTERM handling while running.
int RunServe(const ConfigOverrides& flags);

// The `serve` subcommand on a CLI11 app: registers its options in the
// constructor; after app.parse(), parsed() tells whether it was chosen and
// Run() runs it. The object must outlive the parse.
class ServeCommand {
 public:
  explicit ServeCommand(CLI::App& app);
  bool parsed() const;
  int Run() const;

 private:
  struct Args;
  CLI::App* cmd_;
  std::shared_ptr<Args> args_;
};

}  // namespace servodrift::server
