// HTTP API, acceptance profiles: limits per gyro model (api/api.h).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/post.hpp>
#include <charconv>
#include <chrono>
#include <cmath>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "campaigns/window_fit.h"
#include "wire/json_util.h"

namespace servodrift::server {

json Api::Impl::ProfileJson(const AcceptanceProfile& p) {
  return {{"model", p.model},
          {"limits", ParseOrEmpty(p.limits_json)},
          {"updated_at", Num(p.updated_at)}};
}

void Api::Impl::ListProfiles(Request&, const PathParams&, Reply reply) {
  auto list = readers.With([&](StoreReader& r) { return r.ListProfiles(); });
  if (!list) return reply(Response::FromError(list.error()));
  json out = json::array();
  for (const AcceptanceProfile& p : *list) out.push_back(ProfileJson(p));
  reply(Response::Json(200, {{"profiles", out}}));
}

// Body: {"limits": {...}} with core::Limits' keys (ParseLimits).
void Api::Impl::PutProfile(Request& req, const PathParams& p, Reply reply) {
  const std::string model = p.at("model");
  if (model.empty())
    return reply(BadRequest(core::ErrorCode::kInvalidArgument, "model: expected a name"));
  auto body = ParseJsonObject(req.body);
  if (!body) return reply(Response::FromError(body.error()));
  if (auto e = RefuseUnknownFields(*body, {"limits"})) return reply(Response::FromError(*e));
  if (!body->contains("limits") || !(*body)["limits"].is_object()) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument, "limits: expected an object"));
  }
  auto l = ParseLimits((*body)["limits"]);
  if (!l) return reply(Response::FromError(l.error()));
  const std::string limits = (*body)["limits"].dump();
  SubmitAudited<std::monostate>(
      reply, req, "profile.put", "profile:" + model,
      [model, limits](Store& s, AuditChange& change) -> Status {
        auto before = s.reader().GetProfile(model);
        if (!before && before.error().code != core::ErrorCode::kNotFound) return before.error();
        auto st = s.SetProfile(model, limits);
        if (!st) return st;
        change.before =
            before ? json{{"limits", ParseOrEmpty(before->limits_json)}} : json(nullptr);
        change.after = {{"limits", ParseOrEmpty(limits)}};
        return st;
      },
      [model, limits](Status st, const Reply& r) {
        if (!st) return r(Response::FromError(st.error()));
        r(Response::Json(200, {{"model", model}, {"limits", json::parse(limits)}}));
      });
}

}  // namespace servodrift::server
