// `servodrift audit verify` and `servodrift keys create|list|revoke`: the
// audit trail checked offline, and API keys managed without HTTP (the
// bootstrap of a fresh install). See README.md, "Users, roles and the audit
// trail".
#pragma once

#include <memory>

namespace CLI {
class App;
}

namespace servodrift::server {

// Registers the `audit` and `keys` subcommands on a CLI11 app; after
// app.parse(), parsed() tells whether one was chosen and Run() runs it and
// returns the exit code:
//   audit verify --db PATH   0 "N entries, chain intact"; 1 the first broken
//                            seq and why; 2 no database or unreadable
//   keys create NAME --role R --db PATH   prints the key (shown once); the
//                            writer lock is taken, so `serve` must not run on
//                            the file (then 2, database_in_use)
//   keys list --db PATH      one line per key, no hashes
//   keys revoke NAME --db PATH
// keys create / revoke are audited with the actor "cli" (role admin).
// The object must outlive the parse.
class UsersCommands {
 public:
  explicit UsersCommands(CLI::App& app);
  bool parsed() const;
  int Run() const;

 private:
  struct Args;
  std::shared_ptr<Args> args_;
};

}  // namespace servodrift::server
