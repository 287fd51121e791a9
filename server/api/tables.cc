// HTTP API, servo tables: create, list, rotate the ingest token (api/api.h).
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
#include "wire/json_util.h"

namespace servodrift::server {

void Api::Impl::CreateTable(Request& req, const PathParams&, Reply reply) {
  auto body = ParseJsonObject(req.body);
  if (!body) return reply(Response::FromError(body.error()));
  const json& b = *body;
  if (auto e = RefuseUnknownFields(b, {"name", "latitude_deg", "angle_unit"})) {
    return reply(Response::FromError(*e));
  }
  if (!b.contains("name") || !b["name"].is_string()) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument, "name: expected a string"));
  }
  double lat = 0;
  if (b.contains("latitude_deg")) {
    if (!b["latitude_deg"].is_number()) {
      return reply(
          BadRequest(core::ErrorCode::kInvalidArgument, "latitude_deg: expected a number"));
    }
    lat = b["latitude_deg"].get<double>();
  } else if (options.default_latitude_deg) {
    lat = *options.default_latitude_deg;
  } else {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                            "latitude_deg: required (the table's latitude in degrees, -90..90); "
                            "no default_latitude_deg is configured for this service"));
  }
  std::string name = b["name"].get<std::string>();
  AngleUnit unit = AngleUnit::kDeg;
  if (b.contains("angle_unit")) {
    auto parsed = ParseAngleUnitField(b["angle_unit"]);
    if (!parsed) return reply(BadRequest(parsed.error().code, parsed.error().message));
    unit = *parsed;
  }
  SubmitAudited<CreatedTable>(
      reply, req, "table.create", "table:" + name,
      [name, lat, unit](Store& s, AuditChange& change) -> core::Result<CreatedTable> {
        auto t = s.CreateTable(name, lat, unit);
        if (!t) return t.error();
        change.after = {{"id", t->id},
                        {"name", t->name},
                        {"latitude_deg", lat},
                        {"angle_unit", AngleUnitName(unit)}};
        return t;
      },
      [](core::Result<CreatedTable> t, const Reply& r) {
        if (!t) return r(Response::FromError(t.error()));
        r(Response::Json(201,
                         {{"id", t->id}, {"name", t->name}, {"ingest_token", t->ingest_token}}));
      });
}

// POST /api/v1/tables/{name}/token: a new ingest token for the table. The
// old one is refused by every hello checked after the commit (hellos are
// serialised with writes on the writer); streams that already said hello
// go on until they close, since a token is checked only at the hello.
void Api::Impl::RotateTableToken(Request& req, const PathParams& p, Reply reply) {
  auto it = p.find("name");
  if (it == p.end()) return reply(Response::Error(core::ErrorCode::kNotFound, "no such table"));
  std::string name = it->second;
  // Audited without the token: after says only that a new one was issued.
  SubmitAudited<std::string>(
      reply, req, "table.rotate_token", "table:" + name,
      [name](Store& s, AuditChange& change) -> core::Result<std::string> {
        auto t = s.RotateTableToken(name);
        if (!t) return t.error();
        change.after = {{"table", name}, {"token", "rotated"}};
        return t;
      },
      [name](core::Result<std::string> t, const Reply& r) {
        if (!t) return r(Response::FromError(t.error()));
        r(Response::Json(200, {{"table", name}, {"token", *t}}));
      });
}

void Api::Impl::ListTables(Request&, const PathParams&, Reply reply) {
  auto tables = readers.With([](StoreReader& r) { return r.ListTables(); });
  if (!tables) return reply(Response::FromError(tables.error()));
  json out = json::array();
  for (const TableInfo& t : *tables) {
    out.push_back({{"id", t.id},
                   {"name", t.name},
                   {"latitude_deg", t.latitude_deg},
                   {"angle_unit", AngleUnitName(t.angle_unit)},
                   {"created_at", Num(t.created_at)}});
  }
  reply(Response::Json(200, {{"tables", out}}));
}

}  // namespace servodrift::server
