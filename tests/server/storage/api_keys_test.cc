// Named API keys (storage/api_keys.cc): the key is random and stored only as
// its SHA-256, found again by the key, revocable, names checked.
#include "storage/api_keys.h"

#include <gtest/gtest.h>

#include <memory>
#include <span>
#include <string>

namespace servodrift::server {
namespace {

std::unique_ptr<Store> Memory() {
  auto s = Store::Open(":memory:");
  EXPECT_TRUE(s.ok());
  return std::move(s).value();
}

TEST(ApiKeys, TheHashIsStoredNotTheKey) {
  auto s = Memory();
  auto k = CreateApiKey(*s, "quinn", "qa", "admin");
  ASSERT_TRUE(k.ok()) << k.error().message;
  EXPECT_EQ(k->key.size(), 64u);  // 256 random bits, hex
  EXPECT_EQ(k->info.role, "qa");
  EXPECT_EQ(k->info.created_by, "admin");
  auto st = s->db().Prepare("SELECT key_hash FROM api_keys WHERE name = 'quinn'");
  ASSERT_TRUE(st.ok());
  ASSERT_TRUE(st.value().Step().value());
  const auto blob = st.value().ColumnBlob(0);
  const std::string stored(reinterpret_cast<const char*>(blob.data()), blob.size());
  EXPECT_EQ(stored, HashToken(k->key));
  EXPECT_EQ(stored.find(k->key), std::string::npos);
  // No column anywhere in the row holds the key's text.
  auto any = s->db().Prepare(
      "SELECT count(*) FROM api_keys WHERE instr(name || role || created_by, ?1) > 0 "
      "OR instr(CAST(key_hash AS TEXT), ?1) > 0");
  ASSERT_TRUE(any.ok());
  any.value().Bind(1, std::string_view(k->key));
  ASSERT_TRUE(any.value().Step().value());
  EXPECT_EQ(any.value().ColumnInt64(0), 0);
}

TEST(ApiKeys, FoundByTheKeyOnly) {
  auto s = Memory();
  auto a = CreateApiKey(*s, "otto", "operator", "admin");
  auto b = CreateApiKey(*s, "vera", "viewer", "admin");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NE(a->key, b->key);
  auto found = FindApiKey(s->reader(), a->key);
  ASSERT_TRUE(found.ok());
  ASSERT_TRUE(found->has_value());
  EXPECT_EQ((*found)->name, "otto");
  EXPECT_EQ((*found)->role, "operator");
  std::string wrong = a->key;
  wrong.back() = wrong.back() == '0' ? '1' : '0';
  EXPECT_FALSE(FindApiKey(s->reader(), wrong)->has_value());
  EXPECT_FALSE(FindApiKey(s->reader(), "")->has_value());
}

TEST(ApiKeys, RevokedKeysStayListedAndKeepTheirName) {
  auto s = Memory();
  auto k = CreateApiKey(*s, "otto", "operator", "admin");
  ASSERT_TRUE(k.ok());
  auto before = RevokeApiKey(*s, "otto");
  ASSERT_TRUE(before.ok());
  EXPECT_FALSE(before->revoked_at.has_value());
  auto found = FindApiKey(s->reader(), k->key);
  ASSERT_TRUE(found.ok() && found->has_value());
  EXPECT_TRUE((*found)->revoked_at.has_value());
  EXPECT_EQ(RevokeApiKey(*s, "otto").error().code, core::ErrorCode::kAlreadyExists);
  EXPECT_EQ(RevokeApiKey(*s, "nobody").error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(CreateApiKey(*s, "otto", "admin", "admin").error().code,
            core::ErrorCode::kAlreadyExists);
  auto list = ListApiKeys(s->reader());
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 1u);
  EXPECT_TRUE((*list)[0].revoked_at.has_value());
}

TEST(ApiKeys, NamesAndRolesAreChecked) {
  auto s = Memory();
  for (const char* bad : {"", "admin", "reader", "cli", "with space", "new\nline", "é"}) {
    EXPECT_EQ(CreateApiKey(*s, bad, "viewer", "admin").error().code,
              core::ErrorCode::kInvalidArgument)
        << bad;
  }
  EXPECT_EQ(CreateApiKey(*s, std::string(65, 'a'), "viewer", "admin").error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(CreateApiKey(*s, "root", "root", "admin").error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_TRUE(CreateApiKey(*s, "lab-qa.1@site", "qa", "admin").ok());
}

TEST(ApiKeys, TouchRecordsTheLastUse) {
  auto s = Memory();
  auto k = CreateApiKey(*s, "otto", "operator", "admin");
  ASSERT_TRUE(k.ok());
  EXPECT_FALSE(k->info.last_used_at.has_value());
  ASSERT_TRUE(TouchApiKey(*s, k->info.id, 1.8e9).ok());
  auto found = FindApiKey(s->reader(), k->key);
  ASSERT_TRUE(found.ok() && found->has_value());
  EXPECT_EQ((*found)->last_used_at, 1.8e9);
}

}  // namespace
}  // namespace servodrift::server
