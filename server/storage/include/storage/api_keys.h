// Named API keys (schema/0006_users_audit.sql, api_keys): a name, a role and
// the SHA-256 of a random key shown once at creation. The HTTP router
// resolves a bearer token to a key through FindApiKey (net/router.h
// RouterOptions::resolve_identity); the roles and what each may do are in
// README.md, "Users, roles and the audit trail".
//
// Free functions over the Store (writer thread) and a StoreReader (any one
// thread per reader), like the rest of storage/.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "storage/store.h"

namespace servodrift::server {

// The roles, lowest first: "viewer", "operator", "qa", "admin".
bool IsApiKeyRole(std::string_view role);

// Names a key may not take: those of the built-in identities of the
// bootstrap admin token ("admin"), the read token ("reader"), the command
// line ("cli") and "anonymous".
bool IsReservedKeyName(std::string_view name);

struct ApiKeyInfo {
  std::int64_t id = 0;
  std::string name;
  std::string role;  // IsApiKeyRole
  double created_at = 0;
  std::string created_by;
  std::optional<double> revoked_at;
  std::optional<double> last_used_at;
};

// What CreateApiKey returns: the only time the plain key is visible.
struct CreatedApiKey {
  ApiKeyInfo info;
  std::string key;  // 64 hex digits (GenerateToken)
};

// Creates a key: a fresh GenerateToken, stored as HashToken. Errors:
// "invalid_argument" (a name ValidateName refuses or a reserved one, an
// unknown role), "already_exists" (the name is taken, revoked keys
// included), "random_failed", sqlite_*.
core::Result<CreatedApiKey> CreateApiKey(Store& s, std::string_view name, std::string_view role,
                                         std::string_view created_by);

// Sets revoked_at = now on the named key and returns it as it was before.
// "not_found"; "already_exists" when it is already revoked.
core::Result<ApiKeyInfo> RevokeApiKey(Store& s, std::string_view name);

// last_used_at = at for key `id` (no error for an unknown id).
Status TouchApiKey(Store& s, std::int64_t id, double at);

// The key whose hash is SHA-256(token), revoked or not, or nullopt: looked
// up by hash, then the stored hash compared in constant time (TokenMatches);
// the same work when no key matches.
core::Result<std::optional<ApiKeyInfo>> FindApiKey(StoreReader& r, std::string_view token);

// Every key by name (no hashes).
core::Result<std::vector<ApiKeyInfo>> ListApiKeys(StoreReader& r);

}  // namespace servodrift::server
