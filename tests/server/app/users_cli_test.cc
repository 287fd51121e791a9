// `servodrift keys` and `servodrift audit verify` (server/app/users_cli.cc),
// run as the real binary on a database file: a key made without HTTP, the
// chain checked, and a row tampered with through raw SQL (triggers dropped)
// found by its seq.
#include <gtest/gtest.h>

#include <string>

#include "storage/sqlite.h"
#include "support/process.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

using test_support::RunShell;
using test_support::ShellOutput;
using test_support::TempDir;

class UsersCli : public ::testing::Test {
 protected:
  ShellOutput Run(const std::string& args) {
    return RunShell(std::string("'") + SERVODRIFT_BINARY + "' " + args + " --db '" + db_ + "'",
                    dir_.file("err.txt"));
  }
  TempDir dir_{"servodrift_users_cli_"};
  std::string db_ = dir_.file("s.db");
};

TEST_F(UsersCli, KeysAndAnIntactChain) {
  ShellOutput made = Run("keys create quinn --role qa");
  ASSERT_EQ(made.exit_code, 0) << made.err;
  const std::string key = made.out.substr(0, made.out.find('\n'));
  EXPECT_EQ(key.size(), 64u) << made.out;
  EXPECT_EQ(Run("keys create quinn --role qa").exit_code, 2);  // the name is taken
  ASSERT_EQ(Run("keys create otto --role operator").exit_code, 0);
  ShellOutput list = Run("keys list");
  ASSERT_EQ(list.exit_code, 0) << list.err;
  EXPECT_NE(list.out.find("quinn\tqa\tactive"), std::string::npos) << list.out;
  EXPECT_EQ(list.out.find(key), std::string::npos);
  ASSERT_EQ(Run("keys revoke otto").exit_code, 0);
  EXPECT_NE(Run("keys list").out.find("otto\toperator\trevoked"), std::string::npos);
  ShellOutput v = Run("audit verify");
  EXPECT_EQ(v.exit_code, 0) << v.err;
  EXPECT_EQ(v.out, "3 entries, chain intact\n");
}

TEST_F(UsersCli, ATamperedRowIsNamed) {
  for (const char* name : {"a1", "a2", "a3"}) {
    ASSERT_EQ(Run(std::string("keys create ") + name + " --role viewer").exit_code, 0);
  }
  {
    auto db = Database::Open(db_);
    ASSERT_TRUE(db.ok());
    // The database refuses the change while its trigger stands.
    EXPECT_FALSE(db.value().Exec("UPDATE audit_log SET actor = 'eve' WHERE seq = 2").ok());
    ASSERT_TRUE(db.value().Exec("DROP TRIGGER audit_log_no_update").ok());
    ASSERT_TRUE(db.value().Exec("UPDATE audit_log SET actor = 'eve' WHERE seq = 2").ok());
  }
  ShellOutput v = Run("audit verify");
  EXPECT_EQ(v.exit_code, 1) << v.out << v.err;
  EXPECT_NE(v.out.find("3 entries, chain BROKEN at seq 2"), std::string::npos) << v.out;
}

TEST_F(UsersCli, NoDatabase) { EXPECT_EQ(Run("audit verify").exit_code, 2); }

}  // namespace
}  // namespace servodrift::server
