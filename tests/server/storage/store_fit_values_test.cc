// StoreReader::ListGyroFitValues (server/storage/store.cc): the numbers at
// JSON paths of every fit of a gyro's runs of one status, extracted in
// SQLite, on an in-memory store.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "storage/store.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

std::int64_t MakeRun(Store& s, const std::string& serial, bool finish) {
  RunSpec spec;
  spec.gyro_serial = serial;
  spec.table_name = "T1";
  auto run = s.CreateRun(spec);
  EXPECT_TRUE(run.ok());
  if (finish) {
    EXPECT_TRUE(s.FinishRun(run->id).ok());
  }
  return run->id;
}

std::int64_t Fit(Store& s, std::int64_t run, const std::string& result) {
  FitSpec f;
  f.run_id = run;
  f.method = "refined";
  f.fit_from = 1.75e9;
  f.fit_to = f.fit_from + 86400;
  f.result_json = result;
  auto id = s.SaveFit(f);
  EXPECT_TRUE(id.ok());
  return *id;
}

TEST(ListGyroFitValues, ExtractsPathsOfTheGyrosRunsByStatus) {
  auto store = Store::Open(":memory:");
  ASSERT_TRUE(store.ok());
  Store& s = **store;
  ASSERT_TRUE(s.CreateTable("T1", 40).ok());
  const std::int64_t r1 = MakeRun(s, "G1", true);
  const std::int64_t r2 = MakeRun(s, "G1", true);
  const std::int64_t active = MakeRun(s, "G1", false);
  const std::int64_t other = MakeRun(s, "G2", true);
  const std::int64_t f2 = Fit(s, r2, R"({"drift": {"a0": 3.5}, "model": {"w": 7}})");
  const std::int64_t f1 = Fit(s, r1, R"({"drift": {"a0": 1.25, "big": [1, 2, 3]}})");
  const std::int64_t bad = Fit(s, r1, "not json");
  Fit(s, active, R"({"drift": {"a0": 9}})");
  Fit(s, other, R"({"drift": {"a0": 9}})");
  const std::vector<std::string> paths = {"$.drift.a0", "$.model.w"};
  auto fits = s.reader().ListGyroFitValues("G1", RunStatus::kFinished, paths);
  ASSERT_TRUE(fits.ok()) << fits.error().message;
  ASSERT_EQ(fits->size(), 3u);
  // By run id, then fit id.
  EXPECT_EQ((*fits)[0].id, f1);
  EXPECT_EQ((*fits)[0].run_id, r1);
  EXPECT_EQ(json::parse((*fits)[0].result_json), json::parse("[1.25, null]"));
  EXPECT_EQ((*fits)[1].id, bad);
  EXPECT_EQ((*fits)[1].result_json, "");  // not valid JSON: null
  EXPECT_EQ((*fits)[2].id, f2);
  EXPECT_EQ(json::parse((*fits)[2].result_json), json::parse("[3.5, 7]"));
  EXPECT_EQ((*fits)[2].method, "refined");
  EXPECT_DOUBLE_EQ((*fits)[2].fit_from, 1.75e9);

  auto act = s.reader().ListGyroFitValues("G1", RunStatus::kActive, paths);
  ASSERT_TRUE(act.ok());
  EXPECT_EQ(act->size(), 1u);
  auto none = s.reader().ListGyroFitValues("NOPE", RunStatus::kFinished, paths);
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->empty());
  EXPECT_EQ(s.reader().ListGyroFitValues("G1", RunStatus::kFinished, {"$.a"}).error().code,
            servodrift::core::ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace servodrift::server
