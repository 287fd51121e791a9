// The error codes (core/error_code.h): one enumeration whose wire strings are
// unique, lower_snake_case and round-trip.
#include "core/error_code.h"

#include <gtest/gtest.h>

#include <set>
#include <string>

#include "core/result.h"

namespace servodrift::core {
namespace {

TEST(ErrorCode, EveryCodeRoundTripsThroughItsWireString) {
  ASSERT_GT(std::size(kAllErrorCodes), 50u);
  for (std::size_t i = 0; i < std::size(kAllErrorCodes); ++i) {
    const ErrorCode c = kAllErrorCodes[i];
    EXPECT_EQ(static_cast<std::size_t>(c), i) << "kAllErrorCodes is in declaration order";
    const std::string_view name = ErrorCodeName(c);
    ASSERT_FALSE(name.empty()) << i;
    EXPECT_EQ(name.data()[name.size()], '\0') << name << ": not NUL-terminated";
    const std::optional<ErrorCode> back = ParseErrorCode(name);
    ASSERT_TRUE(back.has_value()) << name;
    EXPECT_EQ(*back, c) << name;
  }
}

TEST(ErrorCode, WireStringsAreUniqueLowerSnakeCase) {
  std::set<std::string_view> seen;
  for (const ErrorCode c : kAllErrorCodes) {
    const std::string_view name = ErrorCodeName(c);
    EXPECT_TRUE(seen.insert(name).second) << "duplicate wire string " << name;
    for (const char ch : name) {
      EXPECT_TRUE((ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_') << name;
    }
    EXPECT_NE(name.front(), '_') << name;
    EXPECT_NE(name.back(), '_') << name;
  }
}

TEST(ErrorCode, WireStringsClientsSeeAreUnchanged) {
  // A few codes of the HTTP API, the CLI and the stored results, pinned.
  EXPECT_EQ(ErrorCodeName(ErrorCode::kWindowTooShort), "window_too_short");
  EXPECT_EQ(ErrorCodeName(ErrorCode::kSqliteCantopen), "sqlite_cantopen");
  EXPECT_EQ(ErrorCodeName(ErrorCode::kStorageUnavailable), "storage_unavailable");
  EXPECT_EQ(ErrorCodeName(ErrorCode::kInvalidArgument), "invalid_argument");
  EXPECT_EQ(ErrorCodeName(ErrorCode::kTimestampUnit), "timestamp_unit");
  EXPECT_EQ(Error({ErrorCode::kNotFound, "x"}).name(), "not_found");
}

TEST(ErrorCode, UnknownStringsAreNotCodes) {
  EXPECT_FALSE(ParseErrorCode("").has_value());
  EXPECT_FALSE(ParseErrorCode("something_new").has_value());
  EXPECT_FALSE(ParseErrorCode("sqlite_5").has_value());
  EXPECT_FALSE(ParseErrorCode("Not_Found").has_value());
  static_assert(ParseErrorCode("bad_json") == ErrorCode::kBadJson);
}

}  // namespace
}  // namespace servodrift::core
