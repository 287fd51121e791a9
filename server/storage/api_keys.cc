// Named API keys (storage/api_keys.h).
#include "storage/api_keys.h"

#include <array>
#include <span>
#include <utility>

namespace servodrift::server {

namespace {

#define SD_KEYS_STMT(var, db, sql)           \
  auto var##_r = (db).Cached(sql);           \
  if (!var##_r.ok()) return var##_r.error(); \
  CachedStatement var = std::move(var##_r).value()

constexpr std::size_t kMaxKeyNameBytes = 64;

core::Error Invalid(std::string message) {
  return core::Error{core::ErrorCode::kInvalidArgument, std::move(message)};
}

// A key name is what the audit log records as the actor: 1..64 characters
// of [A-Za-z0-9._@-], so it reads unambiguously in logs and reports.
std::optional<std::string> BadKeyName(std::string_view name) {
  if (name.empty()) return std::string("name is empty");
  if (name.size() > kMaxKeyNameBytes) {
    return std::string("name is longer than ") + std::to_string(kMaxKeyNameBytes) + " characters";
  }
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-' || c == '@';
    if (!ok) return std::string("name: only letters, digits and . _ - @ are allowed");
  }
  if (IsReservedKeyName(name)) {
    return std::string("name '") + std::string(name) +
           "' is reserved (the bootstrap admin token is 'admin', the read token 'reader')";
  }
  return std::nullopt;
}

std::optional<double> OptionalDouble(const Statement& st, int col) {
  if (st.ColumnIsNull(col)) return std::nullopt;
  return st.ColumnDouble(col);
}

// Columns: id, name, role, created_at, created_by, revoked_at, last_used_at.
ApiKeyInfo ReadKeyRow(const Statement& st, int first = 0) {
  ApiKeyInfo k;
  k.id = st.ColumnInt64(first);
  k.name = std::string(st.ColumnText(first + 1));
  k.role = std::string(st.ColumnText(first + 2));
  k.created_at = st.ColumnDouble(first + 3);
  k.created_by = std::string(st.ColumnText(first + 4));
  k.revoked_at = OptionalDouble(st, first + 5);
  k.last_used_at = OptionalDouble(st, first + 6);
  return k;
}

}  // namespace

bool IsApiKeyRole(std::string_view role) {
  return role == "viewer" || role == "operator" || role == "qa" || role == "admin";
}

bool IsReservedKeyName(std::string_view name) {
  return name == "admin" || name == "reader" || name == "cli" || name == "anonymous";
}

core::Result<CreatedApiKey> CreateApiKey(Store& s, std::string_view name, std::string_view role,
                                         std::string_view created_by) {
  if (auto bad = BadKeyName(name)) return Invalid(*bad);
  if (!IsApiKeyRole(role)) return Invalid("role: expected viewer, operator, qa or admin");
  auto key = GenerateToken();
  if (!key) return key.error();
  const std::string hash = HashToken(*key);
  const double now = NowUnixSeconds();
  SD_KEYS_STMT(st, s.db(),
               "INSERT INTO api_keys(name, role, key_hash, created_at, created_by) "
               "VALUES (?1, ?2, ?3, ?4, ?5) ON CONFLICT(name) DO NOTHING");
  st->Bind(1, name)
      .Bind(2, role)
      .BindBlob(3, std::as_bytes(std::span(hash)))
      .Bind(4, now)
      .Bind(5, created_by);
  if (auto r = st->Run(); !r) return r.error();
  if (s.db().Changes() == 0) {
    return core::Error{
        core::ErrorCode::kAlreadyExists,
        "a key named '" + std::string(name) + "' exists (revoked keys keep their name)"};
  }
  CreatedApiKey out;
  out.info.id = s.db().LastInsertRowId();
  out.info.name = std::string(name);
  out.info.role = std::string(role);
  out.info.created_at = now;
  out.info.created_by = std::string(created_by);
  out.key = std::move(key).value();
  return out;
}

core::Result<ApiKeyInfo> RevokeApiKey(Store& s, std::string_view name) {
  ApiKeyInfo before;
  {
    SD_KEYS_STMT(st, s.db(),
                 "SELECT id, name, role, created_at, created_by, revoked_at, last_used_at "
                 "FROM api_keys WHERE name = ?1");
    st->Bind(1, name);
    auto row = st->Step();
    if (!row) return row.error();
    if (!*row) {
      return core::Error{core::ErrorCode::kNotFound,
                         std::string("no key named '") + std::string(name) + "'"};
    }
    before = ReadKeyRow(*st);
  }
  if (before.revoked_at) {
    return core::Error{core::ErrorCode::kAlreadyExists,
                       "the key '" + std::string(name) + "' is already revoked"};
  }
  SD_KEYS_STMT(up, s.db(), "UPDATE api_keys SET revoked_at = ?1 WHERE id = ?2");
  up->Bind(1, NowUnixSeconds()).Bind(2, before.id);
  if (auto r = up->Run(); !r) return r.error();
  return before;
}

Status TouchApiKey(Store& s, std::int64_t id, double at) {
  SD_KEYS_STMT(st, s.db(), "UPDATE api_keys SET last_used_at = ?1 WHERE id = ?2");
  st->Bind(1, at).Bind(2, id);
  return st->Run();
}

core::Result<std::optional<ApiKeyInfo>> FindApiKey(StoreReader& r, std::string_view token) {
  if (token.empty()) return std::optional<ApiKeyInfo>();
  const std::string hash = HashToken(token);
  SD_KEYS_STMT(st, r.db(),
               "SELECT key_hash, id, name, role, created_at, created_by, revoked_at, "
               "last_used_at FROM api_keys WHERE key_hash = ?1");
  st->BindBlob(1, std::as_bytes(std::span(hash)));
  auto row = st->Step();
  if (!row) return row.error();
  static const std::string kDummy(32, '\0');
  if (!*row) {
    (void)TokenMatches(token, kDummy);  // the same work either way
    return std::optional<ApiKeyInfo>();
  }
  const auto blob = st->ColumnBlob(0);
  if (!TokenMatches(token,
                    std::string_view(reinterpret_cast<const char*>(blob.data()), blob.size()))) {
    return std::optional<ApiKeyInfo>();
  }
  return std::optional<ApiKeyInfo>(ReadKeyRow(*st, 1));
}

core::Result<std::vector<ApiKeyInfo>> ListApiKeys(StoreReader& r) {
  SD_KEYS_STMT(st, r.db(),
               "SELECT id, name, role, created_at, created_by, revoked_at, last_used_at "
               "FROM api_keys ORDER BY name");
  std::vector<ApiKeyInfo> out;
  while (true) {
    auto row = st->Step();
    if (!row) return row.error();
    if (!*row) break;
    out.push_back(ReadKeyRow(*st));
  }
  return out;
}

}  // namespace servodrift::server
