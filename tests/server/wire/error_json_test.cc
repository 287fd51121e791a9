// The one error-body builder (wire/error_json.h).
#include "wire/error_json.h"

#include <gtest/gtest.h>

namespace servodrift::server {
namespace {

using nlohmann::json;

TEST(ErrorJson, BodyShape) {
  const json j = ErrorBody({core::ErrorCode::kWindowTooShort, "fit window spans 2.0 h, needs 6 h"});
  ASSERT_TRUE(j.is_object());
  ASSERT_EQ(j.size(), 1u);
  EXPECT_EQ(j["error"]["code"], "window_too_short");
  EXPECT_EQ(j["error"]["message"], "fit window spans 2.0 h, needs 6 h");
  EXPECT_EQ(j["error"].size(), 2u);
}

TEST(ErrorJson, ObjectIsTheBodysInside) {
  const core::Error e{core::ErrorCode::kSqliteCantopen, "cannot open x.db"};
  EXPECT_EQ(ErrorObject(e),
            json::parse(R"({"code":"sqlite_cantopen","message":"cannot open x.db"})"));
  EXPECT_EQ(ErrorBody(e)["error"], ErrorObject(e));
}

TEST(ErrorJson, CodeIsTheWireStringNeverANumber) {
  for (const core::ErrorCode c : core::kAllErrorCodes) {
    const json j = ErrorBody({c, ""});
    ASSERT_TRUE(j["error"]["code"].is_string());
    EXPECT_EQ(j["error"]["code"].get<std::string>(), core::ErrorCodeName(c));
  }
}

}  // namespace
}  // namespace servodrift::server
