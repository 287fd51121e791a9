// The run lifecycle and notes routes (server/api/lifecycle.cc, FinishRun in
// runs.cc) called directly on an in-memory store: finish/abort with a strict
// body, PATCH of the metadata, archive, delete, restore and the include
// filter, notes; for each the happy path, a bad body, an unknown run and
// auth.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "api/api.h"
#include "storage/store.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr char kReadToken[] = "9f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a69788796a5b4c3d2e1f0";

class LifecycleApiTest : public test_support::ApiFixture {
 protected:
  void SetUp() override {
    auto store = Store::Open(":memory:");
    ASSERT_TRUE(store.ok()) << store.error().message;
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
    ApiOptions o;
    o.admin_token = test_support::kAdminToken;
    o.read_token = kReadToken;
    o.deleted_retention_days = 10;
    api_ = std::make_unique<Api>(o, writer_.get(), &metrics_);
    ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45.5})").status,
              201);
  }

  std::int64_t MakeRun(const std::string& serial) {
    Response r = Call("POST", "/api/v1/runs", json{{"gyro", serial}, {"table", "T1"}}.dump());
    EXPECT_EQ(r.status, 201) << r.body;
    return Body(r)["id"].get<std::int64_t>();
  }
  static std::string Url(std::int64_t id, const std::string& tail = "") {
    return "/api/v1/runs/" + std::to_string(id) + tail;
  }
  json GetRun(std::int64_t id) {
    Response r = Call("GET", Url(id), "", kReadToken);
    EXPECT_EQ(r.status, 200) << r.body;
    return Body(r);
  }
  std::vector<std::int64_t> Listed(const std::string& query = "") {
    Response r = Call("GET", "/api/v1/runs" + query, "", kReadToken);
    EXPECT_EQ(r.status, 200) << r.body;
    std::vector<std::int64_t> ids;
    const json body = Body(r);
    for (const json& run : body["runs"]) ids.push_back(run["id"].get<std::int64_t>());
    return ids;
  }
  static std::string Code(const Response& r) { return Body(r)["error"]["code"]; }
  static std::string Message(const Response& r) { return Body(r)["error"]["message"]; }
};

TEST_F(LifecycleApiTest, FinishAndAbortTakeAnExplicitBody) {
  const auto a = MakeRun("G1");
  const auto b = MakeRun("G2");
  const auto c = MakeRun("G3");
  // Unknown fields are refused, listing the valid ones.
  Response unknown = Call("POST", Url(a, "/finish"), R"({"state": "aborted"})");
  EXPECT_EQ(unknown.status, 400);
  EXPECT_EQ(Code(unknown), "invalid_argument");
  EXPECT_NE(Message(unknown).find("'state'"), std::string::npos) << Message(unknown);
  EXPECT_NE(Message(unknown).find("status, reason"), std::string::npos) << Message(unknown);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), R"({"status": "active"})").status, 400);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), R"({"status": 1})").status, 400);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), R"({"reason": 5})").status, 400);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), json{{"reason", std::string(501, 'x')}}.dump()).status,
            400);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), R"({"reason": "a\u0000b"})").status, 400);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), "[1]").status, 400);
  EXPECT_EQ(GetRun(a)["status"], "active");  // nothing applied
  // Auth and unknown run.
  EXPECT_EQ(Call("POST", Url(a, "/finish"), "", "").status, 401);
  EXPECT_EQ(Call("POST", Url(a, "/finish"), "", kReadToken).status, 403);
  EXPECT_EQ(Call("POST", Url(999, "/finish")).status, 404);
  // Abort with a reason; an empty body finishes.
  Response abort =
      Call("POST", Url(a, "/finish"), R"({"status": "aborted", "reason": "table bumped"})");
  ASSERT_EQ(abort.status, 200) << abort.body;
  EXPECT_EQ(Body(abort)["status"], "aborted");
  EXPECT_EQ(Body(abort)["reason"], "table bumped");
  const json run = GetRun(a);
  EXPECT_EQ(run["status"], "aborted");
  EXPECT_EQ(run["lifecycle"]["finish_reason"], "table bumped");
  EXPECT_EQ(run["lifecycle"]["finished_by"], "admin");
  ASSERT_EQ(Call("POST", Url(b, "/finish")).status, 200);
  EXPECT_EQ(GetRun(b)["status"], "finished");
  EXPECT_TRUE(GetRun(b)["lifecycle"]["finish_reason"].is_null());
  ASSERT_EQ(Call("POST", Url(c, "/finish"), R"({"status": "finished"})").status, 200);
  EXPECT_EQ(Call("POST", Url(c, "/finish")).status, 409);
}

TEST_F(LifecycleApiTest, PatchReplacesTheMetadata) {
  const auto a = MakeRun("G1");
  Response ok = Call("PATCH", Url(a), R"({"metadata": {"operator": "kim", "temp_c": 21.5}})");
  ASSERT_EQ(ok.status, 200) << ok.body;
  EXPECT_EQ(Body(ok)["metadata"]["operator"], "kim");
  const json run = GetRun(a);
  EXPECT_EQ(run["metadata"], json({{"operator", "kim"}, {"temp_c", 21.5}}));
  EXPECT_EQ(run["lifecycle"]["metadata_updated_by"], "admin");
  EXPECT_TRUE(run["lifecycle"]["metadata_updated_at"].is_number());
  // Replaced, not merged.
  ASSERT_EQ(Call("PATCH", Url(a), R"({"metadata": {"note": "x"}})").status, 200);
  EXPECT_EQ(GetRun(a)["metadata"], json({{"note", "x"}}));
  // Bad bodies.
  EXPECT_EQ(Call("PATCH", Url(a), R"({"metadata": [1]})").status, 400);
  EXPECT_EQ(Call("PATCH", Url(a), R"({})").status, 400);
  Response unknown = Call("PATCH", Url(a), R"({"status": "finished"})");
  EXPECT_EQ(unknown.status, 400);
  EXPECT_NE(Message(unknown).find("valid: metadata"), std::string::npos);
  Response big = Call("PATCH", Url(a), json{{"metadata", {{"x", std::string(17000, 'a')}}}}.dump());
  EXPECT_EQ(big.status, 400) << big.body;  // the rule of POST /api/v1/runs: 16 KiB
  EXPECT_NE(Message(big).find("16384"), std::string::npos) << Message(big);
  EXPECT_EQ(Call("PATCH", Url(a), R"({"metadata": {"bad\u0001key": 1}})").status, 400);
  EXPECT_EQ(
      Call("POST", "/api/v1/runs",
           json{{"gyro", "G9"}, {"table", "T1"}, {"metadata", {{"x", std::string(17000, 'a')}}}}
               .dump())
          .status,
      400);
  EXPECT_EQ(GetRun(a)["metadata"], json({{"note", "x"}}));
  // Auth, unknown run.
  EXPECT_EQ(Call("PATCH", Url(a), R"({"metadata": {}})", kReadToken).status, 403);
  EXPECT_EQ(Call("PATCH", Url(999), R"({"metadata": {}})").status, 404);
}

TEST_F(LifecycleApiTest, ArchiveDeleteRestoreAndTheIncludeFilter) {
  const auto a = MakeRun("G1");
  const auto b = MakeRun("G2");
  const auto c = MakeRun("G3");
  // Active runs are neither archived nor deleted.
  Response active = Call("POST", Url(a, "/archive"));
  EXPECT_EQ(active.status, 409);
  EXPECT_EQ(Code(active), "run_active");
  EXPECT_EQ(Call("DELETE", Url(a)).status, 409);
  ASSERT_EQ(Call("POST", Url(a, "/finish")).status, 200);
  ASSERT_EQ(Call("POST", Url(b, "/finish"), R"({"status": "aborted"})").status, 200);
  Response archived = Call("POST", Url(a, "/archive"));
  ASSERT_EQ(archived.status, 200) << archived.body;
  EXPECT_TRUE(Body(archived)["lifecycle"]["archived_at"].is_number());
  EXPECT_EQ(Body(archived)["lifecycle"]["archived_by"], "admin");
  Response deleted = Call("DELETE", Url(b));
  ASSERT_EQ(deleted.status, 200) << deleted.body;
  const json life = Body(deleted)["lifecycle"];
  ASSERT_TRUE(life["deleted_at"].is_number());
  EXPECT_DOUBLE_EQ(life["purge_after"].get<double>(),
                   life["deleted_at"].get<double>() + 10 * 86400.0);
  EXPECT_EQ(Listed(), std::vector<std::int64_t>({c}));
  EXPECT_EQ(Listed("?include=archived"), std::vector<std::int64_t>({c, a}));
  EXPECT_EQ(Listed("?include=deleted"), std::vector<std::int64_t>({c, b}));
  EXPECT_EQ(Listed("?include=archived,deleted"), std::vector<std::int64_t>({c, b, a}));
  EXPECT_EQ(Call("GET", "/api/v1/runs?include=everything", "", kReadToken).status, 400);
  // A deleted run is still readable by id, and says so.
  EXPECT_TRUE(GetRun(b)["lifecycle"]["deleted_at"].is_number());
  EXPECT_EQ(Code(Call("PATCH", Url(b), R"({"metadata": {}})")), "run_deleted");
  // Auth and unknown runs.
  const std::vector<std::pair<std::string, std::string>> routes = {
      {"POST", "/archive"}, {"DELETE", ""}, {"POST", "/restore"}};
  for (const auto& [method, tail] : routes) {
    EXPECT_EQ(Call(method, Url(c, tail), "", "").status, 401) << method << tail;
    EXPECT_EQ(Call(method, Url(c, tail), "", kReadToken).status, 403) << method << tail;
    EXPECT_EQ(Call(method, Url(999, tail)).status, 404) << method << tail;
  }
  // Restore brings both back.
  ASSERT_EQ(Call("POST", Url(a, "/restore")).status, 200);
  Response restored = Call("POST", Url(b, "/restore"));
  ASSERT_EQ(restored.status, 200);
  EXPECT_TRUE(Body(restored)["lifecycle"]["deleted_at"].is_null());
  EXPECT_EQ(Listed(), std::vector<std::int64_t>({c, b, a}));
}

TEST_F(LifecycleApiTest, NotesAddListDelete) {
  const auto a = MakeRun("G1");
  const double t = 1.7e9;
  Response n1 = Call("POST", Url(a, "/notes"),
                     json{{"t_from_s", t + 60}, {"text", "table bumped at 14:02"}}.dump());
  ASSERT_EQ(n1.status, 201) << n1.body;
  EXPECT_EQ(Body(n1)["author"], "admin");
  EXPECT_TRUE(Body(n1)["t_to_s"].is_null());
  Response n2 = Call(
      "POST", Url(a, "/notes"),
      json{{"t_from_s", t}, {"t_to_s", t + 3600}, {"text", "door open\nhall"}, {"author", "kim"}}
          .dump());
  ASSERT_EQ(n2.status, 201) << n2.body;
  Response list = Call("GET", Url(a, "/notes"), "", kReadToken);
  ASSERT_EQ(list.status, 200) << list.body;
  const json notes = Body(list)["notes"];
  ASSERT_EQ(notes.size(), 2u);
  EXPECT_EQ(notes[0]["author"], "kim");  // by time
  EXPECT_EQ(notes[0]["t_to_s"], t + 3600);
  EXPECT_EQ(notes[1]["text"], "table bumped at 14:02");
  // Bad bodies.
  const std::string url = Url(a, "/notes");
  EXPECT_EQ(Call("POST", url, R"({"text": "x"})").status, 400);
  EXPECT_EQ(Call("POST", url, json{{"t_from_s", "noon"}, {"text", "x"}}.dump()).status, 400);
  EXPECT_EQ(Call("POST", url, json{{"t_from_s", t}, {"text", ""}}.dump()).status, 400);
  EXPECT_EQ(
      Call("POST", url, json{{"t_from_s", t}, {"text", std::string(2001, 'x')}}.dump()).status,
      400);
  EXPECT_EQ(
      Call("POST", url, json{{"t_from_s", t}, {"t_to_s", t - 1}, {"text", "x"}}.dump()).status,
      400);
  EXPECT_EQ(
      Call("POST", url, json{{"t_from_s", t}, {"text", "x"}, {"author", "a\nb"}}.dump()).status,
      400);
  Response unknown = Call("POST", url, json{{"t_from_s", t}, {"text", "x"}, {"at", 1}}.dump());
  EXPECT_EQ(unknown.status, 400);
  EXPECT_NE(Message(unknown).find("t_from_s, t_to_s, text, author"), std::string::npos);
  // Auth and unknown run / note.
  EXPECT_EQ(Call("POST", url, json{{"t_from_s", t}, {"text", "x"}}.dump(), kReadToken).status, 403);
  EXPECT_EQ(Call("GET", url, "", "").status, 401);
  EXPECT_EQ(Call("POST", Url(999, "/notes"), json{{"t_from_s", t}, {"text", "x"}}.dump()).status,
            404);
  EXPECT_EQ(Call("GET", Url(999, "/notes"), "", kReadToken).status, 404);
  const std::string note_url = "/api/v1/notes/" + std::to_string(Body(n1)["id"].get<int>());
  EXPECT_EQ(Call("DELETE", note_url, "", kReadToken).status, 403);
  Response del = Call("DELETE", note_url);
  ASSERT_EQ(del.status, 200) << del.body;
  EXPECT_EQ(Body(del)["deleted"]["text"], "table bumped at 14:02");
  EXPECT_EQ(Call("DELETE", note_url).status, 404);
  EXPECT_EQ(Call("DELETE", "/api/v1/notes/abc").status, 404);
  EXPECT_EQ(Body(Call("GET", url, "", kReadToken))["notes"].size(), 1u);
}

}  // namespace
}  // namespace servodrift::server
