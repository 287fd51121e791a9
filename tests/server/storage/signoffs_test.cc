// QA sign-offs (storage/signoffs.cc): a decision on a run's campaign fit,
// appended, never changed; the newest is current.
#include "storage/signoffs.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>

namespace servodrift::server {
namespace {

struct Fixture {
  std::unique_ptr<Store> store;
  std::int64_t run = 0;
  std::int64_t campaign_fit = 0;
  std::int64_t manual_fit = 0;
};

Fixture Make(bool with_campaign = true) {
  Fixture f;
  auto s = Store::Open(":memory:");
  EXPECT_TRUE(s.ok());
  f.store = std::move(s).value();
  EXPECT_TRUE(f.store->CreateTable("T1", 45).ok());
  RunSpec spec;
  spec.gyro_serial = "ESG-1";
  spec.table_name = "T1";
  f.run = f.store->CreateRun(spec)->id;
  FitSpec fit;
  fit.run_id = f.run;
  fit.method = "refined";
  fit.result_json = R"({"verdict": {"result": "marginal"}})";
  f.manual_fit = f.store->SaveFit(fit).value();
  if (with_campaign) {
    WindowResultSpec w;
    w.fit = fit;
    w.fit.trigger = "schedule";
    w.fit.result_json = R"({"verdict": {"result": "pass"}})";
    w.window_key = "campaign";
    f.campaign_fit = f.store->SaveWindowResult(w)->fit_id;
  }
  return f;
}

SignoffSpec Spec(std::int64_t run, std::string decision, std::string reason) {
  SignoffSpec s;
  s.run_id = run;
  s.decision = std::move(decision);
  s.reason = std::move(reason);
  s.actor = "quinn";
  s.role = "qa";
  s.at = 1.8e9;
  return s;
}

TEST(Signoffs, DefaultsToTheCurrentCampaignResult) {
  Fixture f = Make();
  auto so = AddSignoff(*f.store, Spec(f.run, "accept", "all checks inside limits"));
  ASSERT_TRUE(so.ok()) << so.error().message;
  EXPECT_EQ(so->fit_id, f.campaign_fit);
  EXPECT_EQ(so->verdict, "pass");
  EXPECT_EQ(so->actor, "quinn");
}

TEST(Signoffs, ANamedFitMustBeTheRuns) {
  Fixture f = Make();
  SignoffSpec s = Spec(f.run, "reject", "marginal outer axis");
  s.fit_id = f.manual_fit;
  auto so = AddSignoff(*f.store, s);
  ASSERT_TRUE(so.ok());
  EXPECT_EQ(so->fit_id, f.manual_fit);
  EXPECT_EQ(so->verdict, "marginal");
  s.fit_id = f.manual_fit + 1000;
  EXPECT_EQ(AddSignoff(*f.store, s).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(AddSignoff(*f.store, Spec(f.run + 1, "accept", "x")).error().code,
            core::ErrorCode::kNotFound);
}

TEST(Signoffs, WithoutACampaignAFitMustBeNamed) {
  Fixture f = Make(false);
  auto so = AddSignoff(*f.store, Spec(f.run, "accept", "ok"));
  ASSERT_FALSE(so.ok());
  EXPECT_EQ(so.error().code, core::ErrorCode::kNotFound);
  EXPECT_NE(so.error().message.find("fit_id"), std::string::npos);
}

TEST(Signoffs, DecisionAndReasonAreChecked) {
  Fixture f = Make();
  EXPECT_EQ(AddSignoff(*f.store, Spec(f.run, "maybe", "x")).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(AddSignoff(*f.store, Spec(f.run, "accept", " \n\t")).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(
      AddSignoff(*f.store, Spec(f.run, "accept", std::string(kMaxSignoffReasonBytes + 1, 'x')))
          .error()
          .code,
      core::ErrorCode::kInvalidArgument);
}

TEST(Signoffs, ANewSignoffSupersedesAndNothingIsOverwritten) {
  Fixture f = Make();
  ASSERT_TRUE(AddSignoff(*f.store, Spec(f.run, "accept", "first look")).ok());
  ASSERT_TRUE(AddSignoff(*f.store, Spec(f.run, "reject", "drift trend seen on review")).ok());
  auto all = ListSignoffs(f.store->reader(), f.run);
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 2u);
  EXPECT_EQ((*all)[0].decision, "accept");
  const std::int64_t ids[] = {f.run, f.run + 1};
  auto current = CurrentSignoffs(f.store->reader(), ids);
  ASSERT_TRUE(current.ok());
  ASSERT_EQ(current->size(), 1u);
  EXPECT_EQ(current->at(f.run).decision, "reject");
  EXPECT_EQ(current->at(f.run).reason, "drift trend seen on review");
  EXPECT_FALSE(f.store->db().Exec("UPDATE signoffs SET decision = 'accept'").ok());
  EXPECT_FALSE(f.store->db().Exec("DELETE FROM signoffs").ok());
  EXPECT_EQ(ListSignoffs(f.store->reader(), f.run)->size(), 2u);
}

}  // namespace
}  // namespace servodrift::server
