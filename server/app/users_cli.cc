// `servodrift audit verify` and `servodrift keys ...` (app/users_cli.h).
#include "app/users_cli.h"

#include <CLI/CLI.hpp>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "storage/api_keys.h"
#include "storage/audit_log.h"
#include "storage/store.h"
#include "wire/json_util.h"

namespace servodrift::server {

using nlohmann::json;

namespace {

constexpr int kExitOk = 0;
constexpr int kExitBroken = 1;  // audit verify: the chain is broken
constexpr int kExitData = 2;

std::string DbOrDefault(const std::string& db) {
  if (!db.empty()) return db;
  const char* env = std::getenv("SERVODRIFT_DB");
  return env != nullptr && *env != 0 ? env : "./var/servodrift.db";
}

json KeyAudit(const ApiKeyInfo& k) {
  return {{"id", k.id},
          {"name", k.name},
          {"role", k.role},
          {"created_at", Num(k.created_at)},
          {"created_by", k.created_by},
          {"revoked_at", Num(k.revoked_at)},
          {"active", !k.revoked_at.has_value()}};
}

AuditEntrySpec CliEntry(std::string action, std::string target, const json& before,
                        const json& after) {
  AuditEntrySpec e;
  e.at = NowUnixSeconds();
  e.actor = "cli";
  e.role = "admin";
  e.action = std::move(action);
  e.target = std::move(target);
  e.before_json = before.dump();
  e.after_json = after.dump();
  return e;
}

}  // namespace

struct UsersCommands::Args {
  CLI::App* audit = nullptr;
  CLI::App* verify = nullptr;
  CLI::App* keys = nullptr;
  CLI::App* create = nullptr;
  CLI::App* list = nullptr;
  CLI::App* revoke = nullptr;
  std::string db;
  std::string name;
  std::string role;

  int Verify() const {
    const std::string path = DbOrDefault(db);
    if (!std::filesystem::exists(path)) {
      std::fprintf(stderr, "servodrift audit verify: no database at %s\n", path.c_str());
      return kExitData;
    }
    auto reader = StoreReader::Open(path);
    if (!reader) {
      std::fprintf(stderr, "servodrift audit verify: %s: %s\n", path.c_str(),
                   reader.error().message.c_str());
      return kExitData;
    }
    auto check = VerifyAuditChain(**reader);
    if (!check) {
      std::fprintf(stderr, "servodrift audit verify: %s: %s\n", path.c_str(),
                   check.error().message.c_str());
      return kExitData;
    }
    if (check->first_broken_seq) {
      std::printf("%lld entries, chain BROKEN at seq %lld: %s\n",
                  static_cast<long long>(check->entries),
                  static_cast<long long>(*check->first_broken_seq), check->reason.c_str());
      return kExitBroken;
    }
    std::printf("%lld entries, chain intact\n", static_cast<long long>(check->entries));
    return kExitOk;
  }

  int Keys() const {
    const std::string path = DbOrDefault(db);
    if (list->parsed()) {
      if (!std::filesystem::exists(path)) {
        std::fprintf(stderr, "servodrift keys list: no database at %s\n", path.c_str());
        return kExitData;
      }
      auto reader = StoreReader::Open(path);
      if (!reader) {
        std::fprintf(stderr, "servodrift keys list: %s\n", reader.error().message.c_str());
        return kExitData;
      }
      auto listed = ListApiKeys(**reader);
      if (!listed) {
        std::fprintf(stderr, "servodrift keys list: %s\n", listed.error().message.c_str());
        return kExitData;
      }
      for (const ApiKeyInfo& k : *listed) {
        std::printf(
            "%s\t%s\t%s\tcreated %s by %s\t%s\n", k.name.c_str(), k.role.c_str(),
            k.revoked_at ? "revoked" : "active", UtcIso8601(k.created_at).c_str(),
            k.created_by.c_str(),
            k.last_used_at ? ("last used " + UtcIso8601(*k.last_used_at)).c_str() : "never used");
      }
      return kExitOk;
    }
    const char* what = create->parsed() ? "create" : "revoke";
    auto store = Store::Open(path);
    if (!store) {
      std::fprintf(stderr, "servodrift keys %s: %s: %s\n", what, path.c_str(),
                   store.error().message.c_str());
      return kExitData;
    }
    Store& s = **store;
    auto scope = s.BeginWrite();
    if (!scope) {
      std::fprintf(stderr, "servodrift keys %s: %s\n", what, scope.error().message.c_str());
      return kExitData;
    }
    std::string key;
    core::Result<AuditEntry> audited = core::Error{core::ErrorCode::kInternal, "not run"};
    if (create->parsed()) {
      auto k = CreateApiKey(s, name, role, "cli");
      if (!k) {
        std::fprintf(stderr, "servodrift keys create: %s\n", k.error().message.c_str());
        return kExitData;
      }
      key = k->key;
      audited = AppendAudit(s, CliEntry("key.create", "key:" + name, nullptr, KeyAudit(k->info)));
    } else {
      auto before = RevokeApiKey(s, name);
      if (!before) {
        std::fprintf(stderr, "servodrift keys revoke: %s\n", before.error().message.c_str());
        return kExitData;
      }
      ApiKeyInfo after = *before;
      after.revoked_at = NowUnixSeconds();
      audited =
          AppendAudit(s, CliEntry("key.revoke", "key:" + name, KeyAudit(*before), KeyAudit(after)));
    }
    if (!audited) {
      std::fprintf(stderr, "servodrift keys %s: %s\n", what, audited.error().message.c_str());
      return kExitData;
    }
    if (auto c = scope.value().Commit(); !c) {
      std::fprintf(stderr, "servodrift keys %s: %s\n", what, c.error().message.c_str());
      return kExitData;
    }
    if (create->parsed()) {
      std::printf("%s\n", key.c_str());
      std::fprintf(stderr,
                   "servodrift keys create: key '%s' (role %s) created; it is shown only this "
                   "once\n",
                   name.c_str(), role.c_str());
    } else {
      std::fprintf(stderr, "servodrift keys revoke: key '%s' revoked\n", name.c_str());
    }
    return kExitOk;
  }
};

UsersCommands::UsersCommands(CLI::App& app) : args_(std::make_shared<Args>()) {
  Args& a = *args_;
  const std::string db_help =
      "the service database (default: $SERVODRIFT_DB, else "
      "./var/servodrift.db)";
  a.audit = app.add_subcommand("audit", "The audit trail of the service's writes");
  a.audit->require_subcommand(1);
  a.verify = a.audit->add_subcommand(
      "verify",
      "Walk the audit log's hash chain and recompute every hash (read-only, safe beside a "
      "running server). Exit 0: \"N entries, chain intact\"; 1: the first broken seq; 2: no "
      "database.");
  a.verify->add_option("--db", a.db, db_help);
  a.keys = app.add_subcommand("keys", "Named API keys without HTTP (bootstrap)");
  a.keys->require_subcommand(1);
  a.create = a.keys->add_subcommand(
      "create", "Create a key and print it (shown once). Needs the writer lock: stop serve.");
  a.create->add_option("NAME", a.name, "key name: letters, digits, . _ - @")->required();
  a.create->add_option("--role", a.role, "viewer | operator | qa | admin")
      ->required()
      ->check(CLI::IsMember({"viewer", "operator", "qa", "admin"}));
  a.create->add_option("--db", a.db, db_help);
  a.list = a.keys->add_subcommand("list", "List the keys: name, role, state, created, last use");
  a.list->add_option("--db", a.db, db_help);
  a.revoke = a.keys->add_subcommand("revoke", "Revoke a key. Needs the writer lock: stop serve.");
  a.revoke->add_option("NAME", a.name, "key name")->required();
  a.revoke->add_option("--db", a.db, db_help);
}

bool UsersCommands::parsed() const { return args_->audit->parsed() || args_->keys->parsed(); }

int UsersCommands::Run() const {
  if (args_->verify->parsed()) return args_->Verify();
  return args_->Keys();
}

}  // namespace servodrift::server
