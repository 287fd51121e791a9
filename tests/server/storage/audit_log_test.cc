// The audit trail (storage/audit_log.cc): the hash chain, append-only at the
// database level, an entry written with its change or not at all, and
// tampering found by VerifyAuditChain.
#include "storage/audit_log.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>

namespace servodrift::server {
namespace {

std::unique_ptr<Store> Memory() {
  auto s = Store::Open(":memory:");
  EXPECT_TRUE(s.ok());
  return std::move(s).value();
}

AuditEntrySpec Entry(std::string action, std::string target, std::string after = "null") {
  AuditEntrySpec e;
  e.at = 1.8e9 + 0.125;
  e.actor = "ada";
  e.role = "admin";
  e.action = std::move(action);
  e.target = std::move(target);
  e.after_json = std::move(after);
  return e;
}

void AppendThree(Store& s) {
  ASSERT_TRUE(AppendAudit(s, Entry("table.create", "table:T1", R"({"name":"T1"})")).ok());
  ASSERT_TRUE(AppendAudit(s, Entry("run.create", "run:1", R"({"id":1})")).ok());
  ASSERT_TRUE(AppendAudit(s, Entry("run.finish", "run:1", R"({"status":"finished"})")).ok());
}

TEST(AuditLog, EntriesChainByHash) {
  auto s = Memory();
  auto a = AppendAudit(*s, Entry("table.create", "table:T1"));
  auto b = AppendAudit(*s, Entry("run.create", "run:1"));
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->seq, 1);
  EXPECT_EQ(b->seq, 2);
  EXPECT_EQ(a->prev_hash, kAuditGenesisHash);
  EXPECT_EQ(b->prev_hash, a->hash);
  EXPECT_EQ(a->hash, AuditRowHash(kAuditGenesisHash, 1, a->entry));
  EXPECT_EQ(a->hash.size(), 64u);
  // Every field is in the hash.
  AuditEntrySpec changed = a->entry;
  changed.actor = "eve";
  EXPECT_NE(AuditRowHash(kAuditGenesisHash, 1, changed), a->hash);
  changed = a->entry;
  changed.at += 1e-6;
  EXPECT_NE(AuditRowHash(kAuditGenesisHash, 1, changed), a->hash);
  EXPECT_NE(AuditRowHash(kAuditGenesisHash, 2, a->entry), a->hash);
  // Field boundaries are part of the text: moving a byte between fields
  // changes the hash.
  AuditEntrySpec x = a->entry, y = a->entry;
  x.action = "ab";
  x.target = "c";
  y.action = "a";
  y.target = "bc";
  EXPECT_NE(AuditRowHash(kAuditGenesisHash, 1, x), AuditRowHash(kAuditGenesisHash, 1, y));
}

TEST(AuditLog, RefusesBadEntries) {
  auto s = Memory();
  EXPECT_EQ(AppendAudit(*s, Entry("", "run:1")).error().code, core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(AppendAudit(*s, Entry("run.create", "run:1", "{not json")).error().code,
            core::ErrorCode::kInvalidArgument);
}

TEST(AuditLog, UpdateAndDeleteAreRefusedBySqlite) {
  auto s = Memory();
  AppendThree(*s);
  auto up = s->db().Exec("UPDATE audit_log SET actor = 'eve' WHERE seq = 2");
  ASSERT_FALSE(up.ok());
  EXPECT_NE(up.error().message.find("append-only"), std::string::npos) << up.error().message;
  auto del = s->db().Exec("DELETE FROM audit_log WHERE seq = 3");
  ASSERT_FALSE(del.ok());
  EXPECT_NE(del.error().message.find("append-only"), std::string::npos) << del.error().message;
  auto list = ListAudit(s->reader(), {});
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 3u);
  EXPECT_EQ((*list)[1].entry.actor, "ada");
}

TEST(AuditLog, AnEntryUndoneWithItsWriteScopeLeavesNoRow) {
  auto s = Memory();
  AppendThree(*s);
  {
    auto scope = s->BeginWrite();
    ASSERT_TRUE(scope.ok());
    ASSERT_TRUE(AppendAudit(*s, Entry("profile.put", "profile:M")).ok());
    // No Commit: the change failed after its entry was written.
  }
  auto list = ListAudit(s->reader(), {});
  ASSERT_TRUE(list.ok());
  EXPECT_EQ(list->size(), 3u);
  auto next = AppendAudit(*s, Entry("profile.put", "profile:M"));
  ASSERT_TRUE(next.ok());
  EXPECT_EQ(next->seq, 4);
  EXPECT_EQ(next->prev_hash, list->back().hash);
  auto check = VerifyAuditChain(s->reader());
  ASSERT_TRUE(check.ok());
  EXPECT_EQ(check->entries, 4);
  EXPECT_FALSE(check->first_broken_seq.has_value());
}

TEST(AuditLog, ListFiltersAndPages) {
  auto s = Memory();
  AppendThree(*s);
  AuditFilter f;
  f.target = "run:1";
  auto runs = ListAudit(s->reader(), f);
  ASSERT_TRUE(runs.ok());
  ASSERT_EQ(runs->size(), 2u);
  EXPECT_EQ((*runs)[0].seq, 2);
  f = {};
  f.after_seq = 1;
  f.limit = 1;
  auto page = ListAudit(s->reader(), f);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->size(), 1u);
  EXPECT_EQ((*page)[0].seq, 2);
  f = {};
  f.actor = "eve";
  EXPECT_TRUE(ListAudit(s->reader(), f)->empty());
}

// Tampering needs the triggers gone (an attacker with the file); the chain
// still tells.
class Tampered : public ::testing::Test {
 protected:
  void SetUp() override {
    s_ = Memory();
    AppendThree(*s_);
    ASSERT_TRUE(VerifyAuditChain(s_->reader())->first_broken_seq == std::nullopt);
    ASSERT_TRUE(s_->db().Exec("DROP TRIGGER audit_log_no_update").ok());
    ASSERT_TRUE(s_->db().Exec("DROP TRIGGER audit_log_no_delete").ok());
  }
  AuditChainCheck Check() {
    auto c = VerifyAuditChain(s_->reader());
    EXPECT_TRUE(c.ok());
    return *c;
  }
  std::unique_ptr<Store> s_;
};

TEST_F(Tampered, AChangedFieldIsFound) {
  ASSERT_TRUE(s_->db()
                  .Exec(R"(UPDATE audit_log SET after_json = '{"status":"aborted"}' WHERE seq = 3)")
                  .ok());
  const AuditChainCheck c = Check();
  EXPECT_EQ(c.entries, 3);
  EXPECT_EQ(c.first_broken_seq, 3);
  EXPECT_NE(c.reason.find("changed"), std::string::npos) << c.reason;
}

TEST_F(Tampered, ARecomputedHashBreaksTheNextLink) {
  // Rewrite row 2 and its own hash: row 3's prev_hash no longer matches.
  AuditEntrySpec e = Entry("run.create", "run:1", R"({"id":99})");
  const std::string h2 = AuditRowHash(ListAudit(s_->reader(), {})->at(0).hash, 2, e);
  auto st = s_->db().Prepare("UPDATE audit_log SET after_json = ?1, hash = ?2 WHERE seq = 2");
  ASSERT_TRUE(st.ok());
  st.value().Bind(1, std::string_view(e.after_json)).Bind(2, std::string_view(h2));
  ASSERT_TRUE(st.value().Run().ok());
  EXPECT_EQ(Check().first_broken_seq, 3);
}

TEST_F(Tampered, ADeletedRowIsFound) {
  ASSERT_TRUE(s_->db().Exec("DELETE FROM audit_log WHERE seq = 2").ok());
  const AuditChainCheck c = Check();
  EXPECT_EQ(c.entries, 2);
  EXPECT_EQ(c.first_broken_seq, 3);
}

TEST_F(Tampered, ADeletedTailIsNotFoundByTheChainAlone) {
  // The chain proves what is there; a truncated tail looks intact (the
  // limit of any hash chain without an external anchor: see
  // server/ARCHITECTURE.md, "The audit trail").
  ASSERT_TRUE(s_->db().Exec("DELETE FROM audit_log WHERE seq = 3").ok());
  const AuditChainCheck c = Check();
  EXPECT_EQ(c.entries, 2);
  EXPECT_FALSE(c.first_broken_seq.has_value());
}

}  // namespace
}  // namespace servodrift::server
