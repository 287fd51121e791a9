// The API's users, audit trail and sign-offs (server/api/keys.cc, audit.cc):
// keys by role on the real route table, every write audited in the same
// transaction, QA sign-off in the run, the gyro route and the run's report.
#include <gtest/gtest.h>

#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "storage/api_keys.h"
#include "storage/audit_log.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using test_support::kAdminToken;

class AuditApiTest : public test_support::ApiFixture {
 protected:
  // A key of `role` created through the API; returns the key.
  std::string Key(const std::string& name, const std::string& role) {
    Response r = Call("POST", "/api/v1/keys", json{{"name", name}, {"role", role}}.dump());
    EXPECT_EQ(r.status, 201) << r.body;
    return Body(r)["key"].get<std::string>();
  }
  json Audit(const std::string& query = "") {
    Response r = Call("GET", "/api/v1/audit" + query);
    EXPECT_EQ(r.status, 200) << r.body;
    return Body(r)["entries"];
  }
  std::int64_t MakeRun(const std::string& token = kAdminToken) {
    Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})", token);
    Response r = Call("POST", "/api/v1/runs", R"({"gyro": "ESG-1", "table": "T1"})", token);
    EXPECT_EQ(r.status, 201) << r.body;
    return Body(r)["id"].get<std::int64_t>();
  }
  // A current "campaign" result with verdict `verdict`, written as the
  // scheduler would.
  std::int64_t CampaignFit(std::int64_t run, const std::string& verdict) {
    std::int64_t id = 0;
    writer_->WithStore([&](Store& s) {
      WindowResultSpec w;
      w.fit.run_id = run;
      w.fit.method = "refined";
      w.fit.trigger = "schedule";
      w.fit.fit_from = 1.7e9;
      w.fit.fit_to = 1.7e9 + 86400;
      w.fit.eval_from = w.fit.fit_to;
      w.fit.eval_to = w.fit.fit_to + 86400;
      w.fit.result_json = json{{"verdict", {{"result", verdict}}}}.dump();
      w.window_key = "campaign";
      id = s.SaveWindowResult(w)->fit_id;
    });
    return id;
  }
};

TEST_F(AuditApiTest, RoleMatrixOnTheRealRoutes) {
  const std::map<std::string, std::string> keys = {{"viewer", Key("vera", "viewer")},
                                                   {"operator", Key("otto", "operator")},
                                                   {"qa", Key("quinn", "qa")},
                                                   {"admin", Key("ada", "admin")}};
  const std::int64_t run = MakeRun();
  CampaignFit(run, "pass");
  const std::string rid = std::to_string(run);
  struct Case {
    const char* method;
    std::string target;
    std::string body;
    int rank;  // 0 viewer, 1 operator, 2 qa, 3 admin
    int ok;    // the success status
  };
  const Case cases[] = {
      {"GET", "/api/v1/runs/" + rid, "", 0, 200},
      {"POST", "/api/v1/runs/" + rid + "/finish", "", 1, 200},
      {"POST", "/api/v1/runs/" + rid + "/signoff", R"({"decision":"accept","reason":"ok"})", 2,
       201},
      {"GET", "/api/v1/audit", "", 2, 200},
      {"PUT", "/api/v1/profiles/M1", R"({"limits": {"residual_std_inner_arcsec": 9}})", 3, 200},
      {"GET", "/api/v1/keys", "", 3, 200},
  };
  const char* roles[] = {"viewer", "operator", "qa", "admin"};
  for (const Case& c : cases) {
    for (int rank = 0; rank < 4; ++rank) {
      Response r = Call(c.method, c.target, c.body, keys.at(roles[rank]));
      if (rank >= c.rank) {
        // finish succeeds once; later calls find the run finished (409).
        EXPECT_TRUE(r.status == c.ok || (r.status == 409 && c.target.ends_with("/finish")))
            << c.method << " " << c.target << " as " << roles[rank] << ": " << r.status << " "
            << r.body;
      } else {
        EXPECT_EQ(r.status, 403) << c.method << " " << c.target << " as " << roles[rank] << ": "
                                 << r.body;
      }
    }
  }
}

TEST_F(AuditApiTest, ARevokedKeyIsRefused) {
  const std::string key = Key("otto", "operator");
  EXPECT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})", key).status,
            201);
  Response revoke = Call("DELETE", "/api/v1/keys/otto");
  ASSERT_EQ(revoke.status, 200) << revoke.body;
  EXPECT_FALSE(Body(revoke)["active"].get<bool>());
  Response r = Call("POST", "/api/v1/tables", R"({"name": "T2", "latitude_deg": 45})", key);
  EXPECT_EQ(r.status, 401) << r.body;
  EXPECT_EQ(Call("DELETE", "/api/v1/keys/otto").status, 409);
  EXPECT_EQ(Call("DELETE", "/api/v1/keys/nobody").status, 404);
  // The list shows it revoked, never a key or hash.
  Response list = Call("GET", "/api/v1/keys");
  ASSERT_EQ(list.status, 200);
  EXPECT_EQ(list.body.find(key), std::string::npos);
  EXPECT_EQ(list.body.find("hash"), std::string::npos);
  EXPECT_FALSE(Body(list)["keys"][0]["active"].get<bool>());
  EXPECT_FALSE(Body(list)["keys"][0]["last_used_at"].is_null());  // it was used once
}

TEST_F(AuditApiTest, EveryWriteIsAuditedWithWhoAndBeforeAfter) {
  const std::string op = Key("otto", "operator");
  const std::int64_t run = MakeRun(op);
  ASSERT_EQ(
      Call("PUT", "/api/v1/profiles/M1", R"({"limits": {"residual_std_inner_arcsec": 9}})").status,
      200);
  ASSERT_EQ(
      Call("PUT", "/api/v1/profiles/M1", R"({"limits": {"residual_std_inner_arcsec": 7}})").status,
      200);
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + std::to_string(run) + "/finish", "", op).status, 200);
  ASSERT_EQ(Call("POST", "/api/v1/tables/T1/token", "", op).status, 200);
  const json entries = Audit();
  std::vector<std::string> actions;
  for (const json& e : entries) actions.push_back(e["action"]);
  const std::vector<std::string> want = {"key.create",        "table.create", "run.create",
                                         "profile.put",       "profile.put",  "run.finish",
                                         "table.rotate_token"};
  EXPECT_EQ(actions, want);
  EXPECT_EQ(entries[0]["actor"], "admin");
  EXPECT_EQ(entries[0]["target"], "key:otto");
  EXPECT_EQ(entries[1]["actor"], "otto");
  EXPECT_EQ(entries[1]["role"], "operator");
  EXPECT_EQ(entries[2]["target"], "run:" + std::to_string(run));
  EXPECT_TRUE(entries[3]["before"].is_null());
  EXPECT_EQ(entries[4]["before"]["limits"]["residual_std_inner_arcsec"], 9);
  EXPECT_EQ(entries[4]["after"]["limits"]["residual_std_inner_arcsec"], 7);
  EXPECT_EQ(entries[5]["before"]["status"], "active");
  EXPECT_EQ(entries[5]["after"]["status"], "finished");
  // No secret reaches the log.
  const std::string text = entries.dump();
  EXPECT_EQ(text.find("ingest_token"), std::string::npos);
  EXPECT_EQ(text.find("\"key\""), std::string::npos);
  for (std::size_t i = 1; i < entries.size(); ++i) {
    EXPECT_EQ(entries[i]["prev_hash"], entries[i - 1]["hash"]);
  }
  // Filters and paging.
  EXPECT_EQ(Audit("?target=profile:M1").size(), 2u);
  EXPECT_EQ(Audit("?actor=otto").size(), 4u);
  Response page = Call("GET", "/api/v1/audit?after=2&limit=2");
  ASSERT_EQ(page.status, 200);
  EXPECT_EQ(Body(page)["entries"][0]["seq"], 3);
  EXPECT_EQ(Body(page)["next_after"], 4);
  // The chain verifies.
  writer_->WithStore([](Store& s) {
    auto c = VerifyAuditChain(s.reader());
    ASSERT_TRUE(c.ok());
    EXPECT_EQ(c->entries, 7);
    EXPECT_FALSE(c->first_broken_seq.has_value());
  });
}

// The lifecycle routes and notes are audited like the other writes, with the
// run's state before and after; a run with a QA sign-off cannot be deleted.
TEST_F(AuditApiTest, LifecycleChangesAndNotesAreAuditedAndASignedOffRunIsKept) {
  const std::int64_t run = MakeRun();
  const std::string rid = std::to_string(run);
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + rid + "/finish").status, 200);
  ASSERT_EQ(Call("PATCH", "/api/v1/runs/" + rid, R"({"metadata": {"bench": 3}})").status, 200);
  Response note =
      Call("POST", "/api/v1/runs/" + rid + "/notes", R"({"t_from_s": 1.7e9, "text": "bump"})");
  ASSERT_EQ(note.status, 201) << note.body;
  const std::string nid = std::to_string(Body(note)["id"].get<std::int64_t>());
  ASSERT_EQ(Call("DELETE", "/api/v1/notes/" + nid).status, 200);
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + rid + "/archive").status, 200);
  ASSERT_EQ(Call("DELETE", "/api/v1/runs/" + rid).status, 200);
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + rid + "/restore").status, 200);

  const json entries = Audit("?target=run:" + rid);
  std::vector<std::string> actions;
  for (const json& e : entries) actions.push_back(e["action"]);
  const std::vector<std::string> want = {"run.create",  "run.finish",  "run.patch",  "note.create",
                                         "note.delete", "run.archive", "run.delete", "run.restore"};
  EXPECT_EQ(actions, want);
  EXPECT_TRUE(entries[2]["before"]["metadata"].empty());
  EXPECT_EQ(entries[2]["after"]["metadata"]["bench"], 3);
  EXPECT_EQ(entries[3]["after"]["text"], "bump");
  EXPECT_EQ(entries[4]["before"]["text"], "bump");
  EXPECT_TRUE(entries[5]["before"]["lifecycle"]["archived_at"].is_null());
  EXPECT_TRUE(entries[5]["after"]["lifecycle"]["archived_at"].is_number());
  EXPECT_TRUE(entries[6]["after"]["lifecycle"]["deleted_at"].is_number());
  EXPECT_TRUE(entries[7]["after"]["lifecycle"]["deleted_at"].is_null());

  // Signed off: archive yes, delete no (409 run_signed_off), nothing audited.
  CampaignFit(run, "pass");
  const std::string qa = Key("quinn", "qa");
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + rid + "/signoff",
                 R"({"decision": "accept", "reason": "within limits"})", qa)
                .status,
            201);
  const std::size_t before = Audit().size();
  Response del = Call("DELETE", "/api/v1/runs/" + rid);
  EXPECT_EQ(del.status, 409) << del.body;
  EXPECT_EQ(Body(del)["error"]["code"], "run_signed_off");
  EXPECT_EQ(Audit().size(), before);
  EXPECT_TRUE(Body(Call("GET", "/api/v1/runs/" + rid))["lifecycle"]["deleted_at"].is_null());
}

TEST_F(AuditApiTest, AFailingWriteLeavesNoAuditRow) {
  MakeRun();
  const std::size_t before = Audit().size();
  // Taken name, unknown table, finished twice, bad profile limits.
  EXPECT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})").status, 409);
  EXPECT_EQ(Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "nope"})").status, 404);
  EXPECT_EQ(Call("POST", "/api/v1/tables/nope/token").status, 404);
  EXPECT_EQ(Call("POST", "/api/v1/runs/999/finish").status, 404);
  EXPECT_EQ(Call("POST", "/api/v1/runs/1/signoff", R"({"decision":"accept","reason":"x"})").status,
            404);  // no campaign result yet
  EXPECT_EQ(Call("POST", "/api/v1/keys", R"({"name": "admin", "role": "qa"})").status, 400);
  EXPECT_EQ(Audit().size(), before);
}

TEST_F(AuditApiTest, SignoffShowsInTheRunTheGyroAndTheReport) {
  const std::string qa = Key("quinn", "qa");
  const std::int64_t run = MakeRun();
  const std::string rid = std::to_string(run);
  const std::int64_t fit = CampaignFit(run, "fail");
  EXPECT_TRUE(Body(Call("GET", "/api/v1/runs/" + rid))["signoff"].is_null());
  // A reason is required.
  EXPECT_EQ(Call("POST", "/api/v1/runs/" + rid + "/signoff", R"({"decision":"accept"})", qa).status,
            400);
  Response so = Call("POST", "/api/v1/runs/" + rid + "/signoff",
                     R"({"decision":"reject","reason":"outer axis noise above limit"})", qa);
  ASSERT_EQ(so.status, 201) << so.body;
  EXPECT_EQ(Body(so)["fit_id"], fit);
  EXPECT_EQ(Body(so)["verdict"], "fail");
  const json r = Body(Call("GET", "/api/v1/runs/" + rid));
  EXPECT_EQ(r["signoff"]["decision"], "reject");
  EXPECT_EQ(r["signoff"]["actor"], "quinn");
  EXPECT_EQ(r["signoff"]["reason"], "outer axis noise above limit");
  const json g = Body(Call("GET", "/api/v1/gyros/ESG-1"));
  EXPECT_EQ(g["runs"][0]["signoff"]["decision"], "reject");
  // A second sign-off supersedes; both are listed.
  ASSERT_EQ(Call("POST", "/api/v1/runs/" + rid + "/signoff",
                 R"({"decision":"accept","reason":"waiver W-12 granted"})", qa)
                .status,
            201);
  const json list = Body(Call("GET", "/api/v1/runs/" + rid + "/signoffs"));
  ASSERT_EQ(list["signoffs"].size(), 2u);
  EXPECT_EQ(list["current"]["decision"], "accept");
  // The audit entry has the previous sign-off as before.
  const json audit = Audit("?target=run:" + rid);
  ASSERT_FALSE(audit.empty());
  EXPECT_EQ(audit.back()["action"], "signoff.create");
  EXPECT_EQ(audit.back()["before"]["decision"], "reject");
  EXPECT_EQ(audit.back()["after"]["decision"], "accept");
  // The run's report carries it, JSON and HTML.
  Response rep = Call("GET", "/api/v1/runs/" + rid + "/report");
  ASSERT_EQ(rep.status, 200) << rep.body;
  const json campaign = Body(rep)["campaigns"][0];
  EXPECT_EQ(campaign["signoff"]["decision"], "accept");
  EXPECT_EQ(campaign["signoff"]["actor"], "quinn");
  EXPECT_TRUE(campaign["signoff"]["this_fit"].get<bool>());
  Response html = Call("GET", "/api/v1/runs/" + rid + "/report.html");
  ASSERT_EQ(html.status, 200);
  EXPECT_NE(html.body.find("QA sign-off: accepted by quinn (qa)"), std::string::npos);
  EXPECT_NE(html.body.find("waiver W-12 granted"), std::string::npos);
}

}  // namespace
}  // namespace servodrift::server
