// The friction list of issue 14 (item 9), API side, handlers called
// directly on an in-memory store: latitude_deg defaulted or required with a
// message, unknown body fields refused with the valid ones listed,
// case-insensitive run filters and search, ISO-8601 times, a table's token
// on HTTP sample posts, Idempotency-Key, the display time zone.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <tuple>
#include <vector>

#include "api/api.h"
#include "support/api_fixture.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

class FrictionTest : public test_support::ApiFixture {
 protected:
  std::string ErrorCode(const Response& r) { return Body(r)["error"]["code"].get<std::string>(); }
  std::string ErrorMessage(const Response& r) {
    return Body(r)["error"]["message"].get<std::string>();
  }
};

class DefaultLatitudeTest : public FrictionTest {
 protected:
  void SetUp() override {
    ApiOptions o;
    o.default_latitude_deg = 48.25;
    ASSERT_NO_FATAL_FAILURE(SetUpWith(o));
  }
};

TEST_F(FrictionTest, LatitudeIsRequiredWithAMessageSayingWhyWhenNoDefaultIsConfigured) {
  Response r = Call("POST", "/api/v1/tables", R"({"name": "T1"})");
  EXPECT_EQ(r.status, 400) << r.body;
  EXPECT_EQ(ErrorCode(r), "invalid_argument");
  EXPECT_NE(ErrorMessage(r).find("latitude_deg: required"), std::string::npos) << r.body;
  EXPECT_NE(ErrorMessage(r).find("default_latitude_deg"), std::string::npos) << r.body;
}

TEST_F(DefaultLatitudeTest, ATableWithoutLatitudeGetsTheConfiguredDefault) {
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1"})").status, 201);
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T2", "latitude_deg": -12.5})").status, 201);
  const json tables = Body(Call("GET", "/api/v1/tables"))["tables"];
  ASSERT_EQ(tables.size(), 2u);
  for (const json& t : tables) {
    EXPECT_DOUBLE_EQ(t["latitude_deg"].get<double>(), t["name"] == "T1" ? 48.25 : -12.5);
  }
}

TEST_F(FrictionTest, UnknownFieldsAreRefusedWithTheValidOnesListed) {
  Response r = Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude": 45})");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(ErrorMessage(r), "unknown field 'latitude'; valid: name, latitude_deg, angle_unit");
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})").status, 201);

  r = Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "T1", "model": "X"})");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(ErrorMessage(r),
            "unknown field 'model'; valid: gyro, table, gyro_model, plan, angle_unit, limits, "
            "metadata");
  r = Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "T1", "limits": {"std_inner": 3}})");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(
      ErrorMessage(r).rfind("unknown limit 'std_inner'; valid: residual_std_inner_arcsec, ", 0), 0u)
      << r.body;
  r = Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "T1", "plan": {"fit": 3}})");
  EXPECT_NE(ErrorMessage(r).find("valid: warmup_h, warmup_max_h, fit_h"), std::string::npos);

  r = Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "T1"})");
  ASSERT_EQ(r.status, 201) << r.body;
  const std::string id = std::to_string(Body(r)["id"].get<std::int64_t>());

  r = Call("POST", "/api/v1/runs/" + id + "/fits", R"({"method": "refined", "window": 1})");
  EXPECT_EQ(ErrorMessage(r), "unknown field 'window'; valid: method, fit, eval");
  r = Call("POST", "/api/v1/runs/" + id + "/fits", R"({"fit": {"from": 1, "until": 2}})");
  EXPECT_EQ(ErrorMessage(r), "unknown field 'fit.until'; valid: from, to");
  r = Call("PUT", "/api/v1/profiles/FOG", R"({"limits": {}, "lim": 1})");
  EXPECT_EQ(ErrorMessage(r), "unknown field 'lim'; valid: limits");
  r = Call("POST", "/api/v1/reports", R"({"from": 0})");
  EXPECT_EQ(ErrorMessage(r), "unknown field 'from'; valid: since, until, timezone");
  r = Call("POST", "/api/v1/runs/" + id + "/finish", R"({"state": "aborted"})");
  EXPECT_EQ(ErrorMessage(r), "unknown field 'state'; valid: status, reason");
  // Nothing was finished by the refused request.
  EXPECT_EQ(Body(Call("GET", "/api/v1/runs/" + id))["status"], "active");
}

TEST_F(FrictionTest, RunFiltersIgnoreCaseAndSearchFindsSubstringsLiterally) {
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "Lab-North", "latitude_deg": 45})").status,
            201);
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "south", "latitude_deg": 45})").status, 201);
  for (const auto& [gyro, table, model] :
       {std::tuple<const char*, const char*, const char*>{"FOG-0101", "Lab-North", "FOG-X"},
        {"fog-0102", "south", "RLG"},
        {"ESG_7%", "south", "esg"}}) {
    ASSERT_EQ(Call("POST", "/api/v1/runs",
                   json{{"gyro", gyro}, {"table", table}, {"gyro_model", model}}.dump())
                  .status,
              201);
  }
  const auto serials = [&](const std::string& query) {
    Response r = Call("GET", "/api/v1/runs?" + query);
    EXPECT_EQ(r.status, 200) << query << ": " << r.body;
    std::vector<std::string> out;
    const json body = Body(r);  // kept: the loop reads into it
    for (const json& run : body["runs"]) out.push_back(run["gyro"]["serial"]);
    return out;
  };
  using V = std::vector<std::string>;
  EXPECT_EQ(serials("gyro=fog-0101"), V{"FOG-0101"});
  EXPECT_EQ(serials("table=LAB-NORTH"), V{"FOG-0101"});
  EXPECT_EQ(serials("table=South"), (V{"ESG_7%", "fog-0102"}));
  EXPECT_EQ(serials("status=ACTIVE").size(), 3u);
  EXPECT_EQ(serials("stage=Warming_Up").size(), 3u);
  EXPECT_EQ(serials("stage=done").size(), 0u);
  EXPECT_EQ(serials("verdict=PASS").size(), 0u);             // no fit yet
  EXPECT_EQ(serials("q=FOG"), (V{"fog-0102", "FOG-0101"}));  // serials
  EXPECT_EQ(serials("q=rlg"), V{"fog-0102"});                // a model
  EXPECT_EQ(serials("q=north"), V{"FOG-0101"});              // a table
  // % and _ are literal, not LIKE wildcards.
  EXPECT_EQ(serials("q=%25"), V{"ESG_7%"});
  EXPECT_EQ(serials("q=G_7"), V{"ESG_7%"});
  EXPECT_EQ(serials("q=F_G").size(), 0u);
  // Creation-time bounds as ISO-8601 or Unix seconds.
  EXPECT_EQ(serials("since=2000-01-01").size(), 3u);
  EXPECT_EQ(serials("until=2000-01-01T00:00:00Z").size(), 0u);
  EXPECT_EQ(serials("since=946684800").size(), 3u);
  Response bad = Call("GET", "/api/v1/runs?since=last-week");
  EXPECT_EQ(bad.status, 400);
  EXPECT_NE(ErrorMessage(bad).find("since: expected Unix seconds"), std::string::npos);
  EXPECT_NE(ErrorMessage(bad).find("2026-01-01T00:00:00Z"), std::string::npos);
}

TEST_F(FrictionTest, ATablesIngestTokenPostsSamplesToItsActiveRunsOnly) {
  Response t = Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})");
  ASSERT_EQ(t.status, 201);
  const std::string table_token = Body(t)["ingest_token"];
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T2", "latitude_deg": 45})").status, 201);
  const auto run_on = [&](const char* table) {
    Response r = Call("POST", "/api/v1/runs", json{{"gyro", "G"}, {"table", table}}.dump());
    EXPECT_EQ(r.status, 201);
    return std::to_string(Body(r)["id"].get<std::int64_t>());
  };
  const std::string mine = run_on("T1"), other = run_on("T2");
  const double t0 = std::floor(NowUnixSeconds()) - 3600;
  const std::string csv = "t,theta_x,theta_y\n" + std::to_string(t0) + ",0.1,0.2\n";
  Response r = Call("POST", "/api/v1/runs/" + mine + "/samples", csv, table_token, "text/csv");
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(Body(r)["accepted"], 1);
  // Another table's run: refused.
  EXPECT_EQ(Call("POST", "/api/v1/runs/" + other + "/samples", csv, table_token, "text/csv").status,
            401);
  // A finished run no longer takes the table's token.
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + mine + "/finish", "").status, 200);
  EXPECT_EQ(Call("POST", "/api/v1/runs/" + mine + "/samples", csv, table_token, "text/csv").status,
            401);
}

TEST_F(FrictionTest, IdempotencyKeyReplaysTheFirstAnswerAndRefusesAnotherBody) {
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})").status, 201);
  const auto post = [&](const std::string& body, const std::string& key) {
    Request q = MakeRequest("POST", "/api/v1/runs", body);
    q.headers["authorization"] = std::string("Bearer ") + test_support::kAdminToken;
    if (!key.empty()) q.headers["idempotency-key"] = key;
    return api_->Call(std::move(q));
  };
  const std::string body = R"({"gyro": "G", "table": "T1"})";
  Response first = post(body, "k-1");
  ASSERT_EQ(first.status, 201) << first.body;
  Response again = post(body, "k-1");
  EXPECT_EQ(again.status, 201);
  EXPECT_EQ(again.body, first.body);  // the same run and token
  bool replayed = false;
  for (const auto& [k, v] : again.headers) replayed |= k == "Idempotent-Replayed" && v == "true";
  EXPECT_TRUE(replayed);
  EXPECT_EQ(Body(Call("GET", "/api/v1/runs"))["runs"].size(), 1u);

  Response conflict = post(R"({"gyro": "H", "table": "T1"})", "k-1");
  EXPECT_EQ(conflict.status, 422);
  EXPECT_EQ(ErrorCode(conflict), "idempotency_conflict");
  // Another key, or none: a new run each time.
  EXPECT_NE(Body(post(body, "k-2"))["id"], Body(first)["id"]);
  EXPECT_EQ(post(body, "").status, 201);
  EXPECT_EQ(Body(Call("GET", "/api/v1/runs"))["runs"].size(), 3u);
  // The same key on another route is another slot; an error is not kept.
  Request tq = MakeRequest("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 1})");
  tq.headers["authorization"] = std::string("Bearer ") + test_support::kAdminToken;
  tq.headers["idempotency-key"] = "k-1";
  Request tq2 = tq;
  EXPECT_EQ(api_->Call(std::move(tq)).status, 409);  // T1 exists
  tq2.body = R"({"name": "T9", "latitude_deg": 1})";
  EXPECT_EQ(api_->Call(std::move(tq2)).status, 201);
  EXPECT_EQ(post(body, std::string(300, 'k')).status, 400);
  EXPECT_EQ(post(body, "two words").status, 400);
}

TEST_F(FrictionTest, ConfigRouteServesTheDisplayTimeZone) {
  Response r = Call("GET", "/api/v1/config");
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(Body(r)["timezone"], "UTC");
}

class LabZoneTest : public FrictionTest {
 protected:
  void SetUp() override {
    ApiOptions o;
    o.timezone = "Europe/Paris";
    ASSERT_NO_FATAL_FAILURE(SetUpWith(o));
  }
};

TEST_F(LabZoneTest, ConfigRouteServesTheConfiguredZone) {
  EXPECT_EQ(Body(Call("GET", "/api/v1/config"))["timezone"], "Europe/Paris");
}

}  // namespace
}  // namespace servodrift::server
