// HTTP API, named API keys: create (the key shown once), list, revoke
// (api/api.h; storage/api_keys.h).
#include <string>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "storage/api_keys.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

json KeyJson(const ApiKeyInfo& k) {
  return {{"id", k.id},
          {"name", k.name},
          {"role", k.role},
          {"created_at", Num(k.created_at)},
          {"created_by", k.created_by},
          {"revoked_at", Num(k.revoked_at)},
          {"last_used_at", Num(k.last_used_at)},
          {"active", !k.revoked_at.has_value()}};
}

}  // namespace

// POST /api/v1/keys {"name", "role"} → 201 {"name", "role", "key", ...}.
// The audit entry records the key's name and role, never the key.
void Api::Impl::CreateKey(Request& req, const PathParams&, Reply reply) {
  auto body = ParseJsonObject(req.body);
  if (!body) return reply(Response::FromError(body.error()));
  const json& b = *body;
  if (!b.contains("name") || !b["name"].is_string()) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument, "name: expected a string"));
  }
  if (!b.contains("role") || !b["role"].is_string() || !ParseRole(b["role"].get<std::string>())) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                            "role: expected viewer, operator, qa or admin"));
  }
  std::string name = b["name"].get<std::string>();
  std::string role = b["role"].get<std::string>();
  const Identity who = Who(req);
  SubmitAudited<CreatedApiKey>(
      reply, who, "key.create", "key:" + name,
      [name, role, by = who.name](Store& s, AuditChange& change) -> core::Result<CreatedApiKey> {
        auto k = CreateApiKey(s, name, role, by);
        if (!k) return k.error();
        change.after = KeyJson(k->info);
        return k;
      },
      [](core::Result<CreatedApiKey> k, const Reply& r) {
        if (!k) return r(Response::FromError(k.error()));
        json out = KeyJson(k->info);
        out["key"] = k->key;
        r(Response::Json(201, out));
      });
}

void Api::Impl::ListKeys(Request&, const PathParams&, Reply reply) {
  auto keys = readers.With([](StoreReader& r) { return ListApiKeys(r); });
  if (!keys) return reply(Response::FromError(keys.error()));
  json out = json::array();
  for (const ApiKeyInfo& k : *keys) out.push_back(KeyJson(k));
  reply(Response::Json(200, {{"keys", out}}));
}

// DELETE /api/v1/keys/{name}: from the commit on, the key is refused (401).
void Api::Impl::RevokeKey(Request& req, const PathParams& p, Reply reply) {
  const std::string name = p.at("name");
  SubmitAudited<ApiKeyInfo>(
      reply, req, "key.revoke", "key:" + name,
      [name](Store& s, AuditChange& change) -> core::Result<ApiKeyInfo> {
        auto before = RevokeApiKey(s, name);
        if (!before) return before.error();
        change.before = KeyJson(*before);
        ApiKeyInfo after = *before;
        after.revoked_at = NowUnixSeconds();
        change.after = KeyJson(after);
        return after;
      },
      [](core::Result<ApiKeyInfo> k, const Reply& r) {
        if (!k) return r(Response::FromError(k.error()));
        r(Response::Json(200, KeyJson(*k)));
      });
}

}  // namespace servodrift::server
