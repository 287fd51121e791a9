// CheckHello (ingest/ingest_session.h) on an in-memory store: a table hello
// naming a gyro serial the store has never seen is refused with the close
// known serials, unless it says new_gyro or the service allows it; and the
// edit distance it uses.
#include <gtest/gtest.h>

#include <string>

#include "ingest/ingest_session.h"
#include "storage/store.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

class CheckHelloTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto s = Store::Open(":memory:");
    ASSERT_TRUE(s.ok()) << s.error().message;
    store_ = std::move(s).value();
    auto t = store_->CreateTable("T1", 45.0);
    ASSERT_TRUE(t.ok()) << t.error().message;
    token_ = t->ingest_token;
    for (const char* serial : {"FOG-0101", "FOG-0102", "RLG-7"}) {
      ASSERT_TRUE(store_->GetOrCreateGyro(serial).ok());
    }
  }
  Hello ByTable(const std::string& gyro, bool new_gyro = false) {
    Hello h;
    h.table = "T1";
    h.gyro = gyro;
    h.token = token_;
    h.new_gyro = new_gyro;
    return h;
  }
  std::unique_ptr<Store> store_;
  std::string token_;
};

TEST_F(CheckHelloTest, AnUnknownSerialIsRefusedNamingTheCloseKnownOnes) {
  HelloCheck c = CheckHello(*store_, ByTable("RLG-77"));
  ASSERT_TRUE(c.refused.has_value());
  EXPECT_FALSE(c.run.has_value());
  EXPECT_FALSE(c.bad_token);
  EXPECT_EQ(*c.refused,
            "unknown gyro serial 'RLG-77' (known serials close to it: RLG-7); a new gyro "
            "needs \"new_gyro\": true in the hello (feed --new-gyro)");
  // Nearest first: FOG-0111 is one edit from FOG-0101, two from FOG-0102.
  c = CheckHello(*store_, ByTable("FOG-0111"));
  ASSERT_TRUE(c.refused.has_value());
  EXPECT_NE(c.refused->find("close to it: FOG-0101, FOG-0102)"), std::string::npos) << *c.refused;
  c = CheckHello(*store_, ByTable("ESG-1"));  // nothing close
  ASSERT_TRUE(c.refused.has_value());
  EXPECT_EQ(c.refused->find("close to it"), std::string::npos) << *c.refused;
  // Nothing was created by the refusals.
  EXPECT_FALSE(store_->reader().GetGyro("RLG-77").ok());
  EXPECT_FALSE(store_->reader().ActiveRunForTable("T1", "RLG-77").ok());
}

TEST_F(CheckHelloTest, AKnownSerialOrNewGyroOrAutoCreationOpensARun) {
  HelloCheck c = CheckHello(*store_, ByTable("FOG-0101"));
  ASSERT_TRUE(c.run.has_value()) << c.refused.value_or("");
  EXPECT_TRUE(c.created);
  c = CheckHello(*store_, ByTable("ESG-1", true));
  ASSERT_TRUE(c.run.has_value()) << c.refused.value_or("");
  EXPECT_TRUE(store_->reader().GetGyro("ESG-1").ok());
  c = CheckHello(*store_, ByTable("ESG-2"), /*auto_create_gyros=*/true);
  EXPECT_TRUE(c.run.has_value()) << c.refused.value_or("");
  // A wrong token is refused for its token first, whatever the serial.
  Hello wrong = ByTable("NOPE");
  wrong.token = std::string(40, 'x');
  c = CheckHello(*store_, wrong);
  EXPECT_TRUE(c.bad_token);
}

TEST(EditDistance, CountsEditsAndStopsAboveTheCap) {
  EXPECT_EQ(EditDistance("FOG-0101", "FOG-0101", 2), 0u);
  EXPECT_EQ(EditDistance("FOG-0101", "FOG-1010", 2), 2u);
  EXPECT_EQ(EditDistance("FOG-0101", "FOG-010", 2), 1u);
  EXPECT_EQ(EditDistance("", "abc", 2), 3u);  // cap + 1
  EXPECT_EQ(EditDistance("kitten", "sitting", 5), 3u);
  EXPECT_EQ(EditDistance("kitten", "sitting", 2), 3u);
  EXPECT_EQ(EditDistance(std::string(1000, 'a'), std::string(1000, 'b'), 2), 3u);
}

TEST(HelloNewGyro, ParsedAndFormatted) {
  auto h = ParseHello(R"({"table": "T", "gyro": "G", "token": "t", "new_gyro": 1})");
  ASSERT_TRUE(h.ok());
  EXPECT_TRUE(h->new_gyro);
  h = ParseHello(R"({"table": "T", "gyro": "G", "token": "t", "new_gyro": true})");
  ASSERT_TRUE(h.ok());
  EXPECT_TRUE(h->new_gyro);
  EXPECT_NE(FormatHello(*h).find(R"("new_gyro":true)"), std::string::npos);
  h = ParseHello(R"({"table": "T", "gyro": "G", "token": "t"})");
  ASSERT_TRUE(h.ok());
  EXPECT_FALSE(h->new_gyro);
  EXPECT_EQ(FormatHello(*h).find("new_gyro"), std::string::npos);
  EXPECT_FALSE(ParseHello(R"({"table": "T", "gyro": "G", "token": "t", "new_gyro": "yes"})").ok());
  EXPECT_FALSE(ParseHello(R"({"run": 3, "token": "t", "new_gyro": true})").ok());
}

}  // namespace
}  // namespace servodrift::server
