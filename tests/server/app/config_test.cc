// Serve configuration: defaults, file < environment < flags, errors naming
// the file and line.
#include "app/config.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;

EnvLookup MapEnv(std::map<std::string, std::string> vars) {
  return [vars = std::move(vars)](const char* name) -> std::optional<std::string> {
    auto it = vars.find(name);
    if (it == vars.end()) return std::nullopt;
    return it->second;
  };
}

class ConfigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = fs::temp_directory_path() /
            ("servodrift_config_test_" + std::to_string(::getpid()) + ".conf");
  }
  void TearDown() override { fs::remove(path_); }
  void Write(const std::string& text) { std::ofstream(path_, std::ios::binary) << text; }
  fs::path path_;
};

TEST_F(ConfigTest, Defaults) {
  auto c = LoadConfig({}, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->http_listen, "127.0.0.1:8080");
  EXPECT_EQ(c->ingest_listen, "127.0.0.1:7411");
  EXPECT_EQ(c->db_path, "./var/servodrift.db");
  EXPECT_TRUE(c->admin_token.empty());
  EXPECT_TRUE(c->read_token.empty());
  EXPECT_EQ(c->log_format, "text");
  EXPECT_EQ(c->limits.header_limit_bytes, 16u * 1024);
  EXPECT_EQ(c->limits.body_limit_bytes, 16u * 1024 * 1024);
  EXPECT_EQ(c->limits.read_timeout, std::chrono::seconds(30));
  EXPECT_EQ(c->limits.max_connections, 1024u);
  EXPECT_EQ(c->ingest_idle_timeout, std::chrono::seconds(600));
}

TEST_F(ConfigTest, IngestIdleTimeout) {
  auto c = ParseConfigText("ingest_idle_timeout_s = 1.5\n", "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->ingest_idle_timeout, std::chrono::milliseconds(1500));
  for (const char* bad : {"0", "-3", "soon", "1e9"}) {
    c = ParseConfigText(std::string("ingest_idle_timeout_s = ") + bad + "\n", "f", {});
    ASSERT_FALSE(c.ok()) << bad;
    EXPECT_NE(c.error().message.find("f:1: ingest_idle_timeout_s"), std::string::npos)
        << c.error().message;
  }
}

TEST_F(ConfigTest, IdleTimeoutAndDeletedRetention) {
  auto c = LoadConfig({}, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->idle_timeout_h, 0);  // off
  EXPECT_EQ(c->deleted_retention_days, 30);
  c = ParseConfigText("idle_timeout_h = 6.5\ndeleted_retention_days = 0\n", "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->idle_timeout_h, 6.5);
  EXPECT_EQ(c->deleted_retention_days, 0);
  for (const char* bad : {"idle_timeout_h = -1", "idle_timeout_h = soon", "idle_timeout_h = 9000",
                          "deleted_retention_days = -2", "deleted_retention_days = 4000",
                          "deleted_retention_days = nan"}) {
    c = ParseConfigText(std::string(bad) + "\n", "f", {});
    ASSERT_FALSE(c.ok()) << bad;
    EXPECT_NE(c.error().message.find("f:1: " + std::string(bad).substr(0, 12)), std::string::npos)
        << c.error().message;
  }
}

TEST_F(ConfigTest, ReportTimeAndReportsDir) {
  auto c = LoadConfig({}, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->report_time.hour, 2);
  EXPECT_EQ(c->report_time.minute, 0);
  EXPECT_TRUE(c->reports_dir.empty());

  c = ParseConfigText("report_time = 23:59\nreports_dir = \"/var/lib/sd reports\"\n", "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->report_time.hour, 23);
  EXPECT_EQ(c->report_time.minute, 59);
  EXPECT_EQ(c->reports_dir, "/var/lib/sd reports");
  c = ParseConfigText("report_time = 7:05\n", "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->report_time.hour, 7);
  EXPECT_EQ(c->report_time.minute, 5);

  for (const char* bad :
       {"24:00", "02:60", "2", "02:5", "02:000", ":30", "-1:00", "02-00", "x:yz", "123:00", ""}) {
    c = ParseConfigText(std::string("# nightly\nreport_time = ") + bad + "\n", "f.conf", {});
    ASSERT_FALSE(c.ok()) << bad;
    EXPECT_EQ(c.error().name(), "config_parse");
    EXPECT_NE(c.error().message.find("f.conf:2: report_time"), std::string::npos)
        << c.error().message;
  }

  c = LoadConfig(
      {}, MapEnv({{"SERVODRIFT_REPORT_TIME", "03:30"}, {"SERVODRIFT_REPORTS_DIR", "/tmp/r"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->report_time.hour, 3);
  EXPECT_EQ(c->report_time.minute, 30);
  EXPECT_EQ(c->reports_dir, "/tmp/r");
  c = LoadConfig({}, MapEnv({{"SERVODRIFT_REPORT_TIME", "noon"}}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_value");
  EXPECT_NE(c.error().message.find("SERVODRIFT_REPORT_TIME"), std::string::npos);
}

TEST_F(ConfigTest, WebRootFromFileEnvAndFlag) {
  auto c = ParseConfigText("web_root = /usr/local/share/servodrift/web\n", "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->web_root, "/usr/local/share/servodrift/web");
  c = LoadConfig({}, MapEnv({{"SERVODRIFT_WEB_ROOT", "/srv/web"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->web_root, "/srv/web");
  ConfigOverrides flags;
  flags.web_root = "web/dist";
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_WEB_ROOT", "/srv/web"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->web_root, "web/dist");
  EXPECT_TRUE(LoadConfig({}, MapEnv({}))->web_root.empty());
}

TEST_F(ConfigTest, EarlyVerdictFromFileEnvAndFlag) {
  auto c = LoadConfig({}, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->early_stop_probability, 0.99);
  EXPECT_EQ(c->early_warn_probability, 0.5);
  EXPECT_EQ(c->early_min_fraction, 0.1);
  EXPECT_EQ(c->early_refresh, std::chrono::seconds(30));
  c = ParseConfigText(
      "early_stop_probability = 0.999\nearly_warn_probability = 0.8\nearly_min_fraction = 0\n"
      "early_refresh_s = 0\n",
      "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->early_stop_probability, 0.999);
  EXPECT_EQ(c->early_warn_probability, 0.8);
  EXPECT_EQ(c->early_min_fraction, 0);
  EXPECT_EQ(c->early_refresh, std::chrono::milliseconds(0));
  for (const char* bad : {"0", "-0.5", "1.01", "likely"}) {
    c = ParseConfigText(std::string("early_stop_probability = ") + bad + "\n", "f", {});
    ASSERT_FALSE(c.ok()) << bad;
    EXPECT_NE(c.error().message.find("f:1: early_stop_probability"), std::string::npos)
        << c.error().message;
  }
  c = LoadConfig({}, MapEnv({{"SERVODRIFT_EARLY_STOP_PROBABILITY", "0.95"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->early_stop_probability, 0.95);
  ConfigOverrides flags;
  flags.early_stop_probability = "0.9";
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_EARLY_STOP_PROBABILITY", "0.95"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->early_stop_probability, 0.9);
  flags.early_stop_probability = "2";
  c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("--early-stop-probability"), std::string::npos);
}

TEST_F(ConfigTest, FileThenEnvThenFlags) {
  Write(
      "# servodrift\n"
      "http_listen = 0.0.0.0:9000\n"
      "ingest_listen=0.0.0.0:9001\n"
      "db = \"/data/file.db\"\n"
      "workers = 3\n"
      "admin_token = from-file-0123456789abcdef\n"
      "read_token = read-file-0123456789abcdef\n"
      "body_limit_bytes = 1024\n"
      "read_timeout_s = 2.5\n"
      "\n");
  ConfigOverrides flags;
  flags.config_file = path_.string();
  // File only.
  auto c = LoadConfig(flags, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->http_listen, "0.0.0.0:9000");
  EXPECT_EQ(c->ingest_listen, "0.0.0.0:9001");
  EXPECT_EQ(c->db_path, "/data/file.db");
  EXPECT_EQ(c->worker_threads, 3);
  EXPECT_EQ(c->admin_token, "from-file-0123456789abcdef");
  EXPECT_EQ(c->limits.body_limit_bytes, 1024u);
  EXPECT_EQ(c->limits.read_timeout, std::chrono::milliseconds(2500));

  // Environment beats the file.
  const auto env = MapEnv({{"SERVODRIFT_HTTP_LISTEN", "127.0.0.1:0"},
                           {"SERVODRIFT_DB", "/env.db"},
                           {"SERVODRIFT_WORKERS", "5"},
                           {"SERVODRIFT_ADMIN_TOKEN", "from-env-0123456789abcdef"},
                           {"SERVODRIFT_LOG_FORMAT", "json"}});
  c = LoadConfig(flags, env);
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->http_listen, "127.0.0.1:0");
  EXPECT_EQ(c->db_path, "/env.db");
  EXPECT_EQ(c->worker_threads, 5);
  EXPECT_EQ(c->admin_token, "from-env-0123456789abcdef");
  EXPECT_EQ(c->read_token, "read-file-0123456789abcdef");  // not overridden
  EXPECT_EQ(c->log_format, "json");

  // Flags beat both.
  flags.http_listen = "[::1]:8443";
  flags.db_path = ":memory:";
  flags.worker_threads = 7;
  flags.log_format = "text";
  c = LoadConfig(flags, env);
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->http_listen, "[::1]:8443");
  EXPECT_EQ(c->db_path, ":memory:");
  EXPECT_EQ(c->worker_threads, 7);
  EXPECT_EQ(c->log_format, "text");
  EXPECT_EQ(c->ingest_listen, "0.0.0.0:9001");  // from the file still
}

TEST_F(ConfigTest, BadFileLineIsReported) {
  Write("http_listen = 127.0.0.1:1\n# fine\n\nworkers = many\n");
  ConfigOverrides flags;
  flags.config_file = path_.string();
  auto c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_parse");
  EXPECT_NE(c.error().message.find(path_.string() + ":4:"), std::string::npos) << c.error().message;
  EXPECT_NE(c.error().message.find("workers"), std::string::npos);

  Write("no equals sign here\n");
  c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find(":1:"), std::string::npos);

  Write("\n\ncolour = blue\n");
  c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find(":3: unknown key 'colour'"), std::string::npos)
      << c.error().message;

  Write("http_listen = nowhere\n");
  c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find(":1:"), std::string::npos);
}

TEST_F(ConfigTest, MissingFileAndBadEnvAndFlags) {
  ConfigOverrides flags;
  flags.config_file = "/nonexistent/servodrift.conf";
  auto c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_io");

  c = LoadConfig({}, MapEnv({{"SERVODRIFT_WORKERS", "0"}}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_value");
  EXPECT_NE(c.error().message.find("SERVODRIFT_WORKERS"), std::string::npos);

  ConfigOverrides bad;
  bad.http_listen = "127.0.0.1:70000";
  c = LoadConfig(bad, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("--http-listen"), std::string::npos);
}

TEST(ListenAddress, ParsesAndFormats) {
  auto a = ParseListenAddress("127.0.0.1:0");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->host, "127.0.0.1");
  EXPECT_EQ(a->port, 0);
  a = ParseListenAddress("[::1]:8080");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->host, "::1");
  EXPECT_EQ(FormatListenAddress(*a), "[::1]:8080");
  EXPECT_FALSE(ParseListenAddress("8080").ok());
  EXPECT_FALSE(ParseListenAddress(":8080").ok());
  EXPECT_FALSE(ParseListenAddress("::1:80").ok());
  EXPECT_FALSE(ParseListenAddress("host:-1").ok());
}

TEST_F(ConfigTest, TlsCertAndKeyFromTheFileOrTheEnvironment) {
  auto c = LoadConfig({}, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->tls_cert, "");  // TLS is off by default
  EXPECT_EQ(c->tls_key, "");

  Write("tls_cert = /etc/sd/cert.pem\ntls_key = \"/etc/sd/key one.pem\"\n");
  ConfigOverrides flags;
  flags.config_file = path_.string();
  c = LoadConfig(flags, MapEnv({}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->tls_cert, "/etc/sd/cert.pem");
  EXPECT_EQ(c->tls_key, "/etc/sd/key one.pem");

  // The environment replaces one (a renewed certificate) or turns TLS off.
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_TLS_CERT", "/run/new.pem"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->tls_cert, "/run/new.pem");
  EXPECT_EQ(c->tls_key, "/etc/sd/key one.pem");
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_TLS_CERT", ""}, {"SERVODRIFT_TLS_KEY", ""}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->tls_cert, "");
  EXPECT_EQ(c->tls_key, "");

  // Environment only.
  c = LoadConfig({}, MapEnv({{"SERVODRIFT_TLS_CERT", "c.pem"}, {"SERVODRIFT_TLS_KEY", "k.pem"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->tls_cert, "c.pem");
  EXPECT_EQ(c->tls_key, "k.pem");
}

TEST_F(ConfigTest, TlsCertWithoutKeyIsAnErrorNamingWhereItWasSet) {
  Write("# tls\ndb = /x.db\ntls_cert = cert.pem\n");
  ConfigOverrides flags;
  flags.config_file = path_.string();
  auto c = LoadConfig(flags, MapEnv({}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_parse");
  EXPECT_EQ(c.error().message, path_.string() +
                                   ":3: tls_cert is set but tls_key is not (TLS needs both, "
                                   "or neither)");

  // The key from the environment completes it.
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_TLS_KEY", "key.pem"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->tls_key, "key.pem");

  // A key alone in the environment names the variable.
  c = LoadConfig({}, MapEnv({{"SERVODRIFT_TLS_KEY", "key.pem"}}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_value");
  EXPECT_EQ(c.error().message,
            "SERVODRIFT_TLS_KEY: tls_key is set but tls_cert is not (TLS needs both, or neither)");

  // Emptying the key in the environment leaves the file's cert alone: named there.
  Write("tls_cert = cert.pem\ntls_key = key.pem\n");
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_TLS_KEY", ""}}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_parse");
  EXPECT_NE(c.error().message.find(path_.string() + ":1: tls_cert is set"), std::string::npos)
      << c.error().message;
}

}  // namespace
}  // namespace servodrift::server

namespace servodrift::server {
namespace {

constexpr char kStrong[] = "4b7e1d9a2c5f8e0b3d6a9c1f4e7b0d2a5c8f1e3b6d9a0c2f5e8b1d4a7c0e3f6b";

TEST(TokenRules, WeakAdminOrReadTokenIsRefusedUnlessAllowed) {
  auto c = LoadConfig({}, MapEnv({{"SERVODRIFT_ADMIN_TOKEN", "a"}}));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().name(), "config_value");
  EXPECT_NE(c.error().message.find("admin_token is too weak"), std::string::npos)
      << c.error().message;
  EXPECT_NE(c.error().message.find("128 bits"), std::string::npos);
  c = LoadConfig({}, MapEnv({{"SERVODRIFT_ADMIN_TOKEN", kStrong},
                             {"SERVODRIFT_READ_TOKEN", "test-read-token"}}));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("read_token is too weak"), std::string::npos)
      << c.error().message;
  // The explicit option accepts it, from the environment or the flag.
  c = LoadConfig(
      {}, MapEnv({{"SERVODRIFT_ADMIN_TOKEN", "a"}, {"SERVODRIFT_ALLOW_WEAK_TOKENS", "true"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_TRUE(c->allow_weak_tokens);
  ConfigOverrides flags;
  flags.allow_weak_tokens = true;
  c = LoadConfig(flags, MapEnv({{"SERVODRIFT_ADMIN_TOKEN", "a"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_TRUE(LoadConfig({}, MapEnv({{"SERVODRIFT_ADMIN_TOKEN", kStrong}})).ok());
}

TEST(TokenRules, ReadTokenEqualToTheAdminTokenIsRefusedEvenWhenWeakOnesAreAllowed) {
  for (const char* allow : {"false", "true"}) {
    auto c = LoadConfig({}, MapEnv({{"SERVODRIFT_ADMIN_TOKEN", kStrong},
                                    {"SERVODRIFT_READ_TOKEN", kStrong},
                                    {"SERVODRIFT_ALLOW_WEAK_TOKENS", allow}}));
    ASSERT_FALSE(c.ok()) << allow;
    EXPECT_NE(c.error().message.find("read_token equals admin_token"), std::string::npos)
        << c.error().message;
  }
}

TEST(AbuseLimits, DefaultsAndKeys) {
  auto c = ParseConfigText("", "x.conf", ServeConfig{});
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->limits.reserved_connections, 16u);
  EXPECT_EQ(c->limits.max_connections_per_address, 128u);
  EXPECT_EQ(c->limits.max_streams, 32u);
  EXPECT_EQ(c->limits.stream_write_timeout, std::chrono::seconds(10));
  EXPECT_EQ(c->ingest_hello_timeout, std::chrono::seconds(5));
  EXPECT_EQ(c->ingest_max_pending_hellos, 64u);
  EXPECT_EQ(c->auth_failure_limit, 10);
  EXPECT_EQ(c->auth_failure_window, std::chrono::seconds(60));
  EXPECT_FALSE(c->allow_weak_tokens);
  c = ParseConfigText(
      "reserved_connections = 4\nmax_connections_per_address = 0\nmax_event_streams = 2\n"
      "stream_write_timeout_s = 0.5\ningest_hello_timeout_s = 2\n"
      "ingest_max_pending_hellos = 8\nauth_failure_limit = 3\nauth_failure_window_s = 30\n"
      "allow_weak_tokens = true\n",
      "x.conf", ServeConfig{});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->limits.reserved_connections, 4u);
  EXPECT_EQ(c->limits.max_connections_per_address, 0u);
  EXPECT_EQ(c->limits.max_streams, 2u);
  EXPECT_EQ(c->limits.stream_write_timeout, std::chrono::milliseconds(500));
  EXPECT_EQ(c->ingest_hello_timeout, std::chrono::seconds(2));
  EXPECT_EQ(c->ingest_max_pending_hellos, 8u);
  EXPECT_EQ(c->auth_failure_limit, 3);
  EXPECT_EQ(c->auth_failure_window, std::chrono::seconds(30));
  EXPECT_TRUE(c->allow_weak_tokens);
  auto bad = ParseConfigText("ingest_max_pending_hellos = 0\n", "x.conf", ServeConfig{});
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("x.conf:1:"), std::string::npos);
  bad = ParseConfigText("allow_weak_tokens = maybe\n", "x.conf", ServeConfig{});
  ASSERT_FALSE(bad.ok());
  c = ParseConfigText("trusted_proxies = 127.0.0.1, ::1\n", "x.conf", ServeConfig{});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->trusted_proxies, (std::vector<std::string>{"127.0.0.1", "::1"}));
  bad = ParseConfigText("trusted_proxies = localhost\n", "x.conf", ServeConfig{});
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("not an IP address"), std::string::npos);
}

// The example shipped for the systemd deployment is a valid config file.
TEST(DeployConfig, ExampleConfigLoads) {
  ConfigOverrides flags;
  flags.config_file = std::string(SERVODRIFT_SOURCE_DIR) + "/deploy/servodrift.conf.example";
  auto c = LoadConfig(flags, [](const char*) -> std::optional<std::string> { return {}; });
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->db_path, "/var/lib/servodrift/servodrift.db");
  EXPECT_EQ(c->ingest_listen, "0.0.0.0:7411");
  EXPECT_EQ(c->log_format, "json");
}

// The friction list (issue 14): the latitude default, the display zone and
// gyro auto-creation as keys and variables; serve --help's variable list is
// the one LoadConfig reads.
TEST_F(ConfigTest, LatitudeDefaultTimeZoneAndGyroCreationKeys) {
  auto c = LoadConfig({}, MapEnv({}));
  ASSERT_TRUE(c.ok());
  EXPECT_FALSE(c->default_latitude_deg.has_value());
  EXPECT_EQ(c->timezone, "UTC");
  EXPECT_FALSE(c->auto_create_gyros);

  c = ParseConfigText(
      "default_latitude_deg = 48.85\ntimezone = Europe/Paris\nauto_create_gyros = true\n", "f", {});
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_DOUBLE_EQ(*c->default_latitude_deg, 48.85);
  EXPECT_EQ(c->timezone, "Europe/Paris");
  EXPECT_TRUE(c->auto_create_gyros);

  for (const char* bad :
       {"default_latitude_deg = 91", "default_latitude_deg = north", "timezone = Mars/Olympus",
        "timezone = ../../etc/passwd", "timezone = Europe/Paris ", "auto_create_gyros = maybe"}) {
    c = ParseConfigText(std::string(bad) + "x\n", "f", {});
    EXPECT_FALSE(c.ok()) << bad;
  }
  c = ParseConfigText("timezone = Mars/Olympus\n", "f", {});
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("f:1: timezone: unknown zone 'Mars/Olympus'"), std::string::npos)
      << c.error().message;

  c = LoadConfig({}, MapEnv({{"SERVODRIFT_DEFAULT_LATITUDE_DEG", "-33.9"},
                             {"SERVODRIFT_TIMEZONE", "America/New_York"},
                             {"SERVODRIFT_AUTO_CREATE_GYROS", "1"}}));
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_DOUBLE_EQ(*c->default_latitude_deg, -33.9);
  EXPECT_EQ(c->timezone, "America/New_York");
  EXPECT_TRUE(c->auto_create_gyros);
}

TEST_F(ConfigTest, ServeHelpListsEveryVariableLoadConfigReads) {
  const std::string help = ServeEnvironmentHelp();
  ASSERT_GE(ServeEnvironment().size(), 17u);
  for (const EnvSetting& e : ServeEnvironment()) {
    EXPECT_NE(help.find(e.var), std::string::npos) << e.var;
    EXPECT_NE(help.find(e.meaning), std::string::npos) << e.var;
    // Each variable is read: a bad value is refused naming it (or a good
    // one accepted) — never an unknown key.
    auto c = LoadConfig({}, MapEnv({{e.var, "\x01"}}));
    if (!c.ok()) {
      const std::string& m = c.error().message;
      EXPECT_TRUE(m.find(e.var) != std::string::npos || m.find(e.key) != std::string::npos) << m;
      EXPECT_EQ(c.error().message.find("unknown key"), std::string::npos) << c.error().message;
    }
  }
  EXPECT_EQ(help.find(".cc"), std::string::npos) << help;
  EXPECT_EQ(help.find("config.h"), std::string::npos) << help;
}

}  // namespace
}  // namespace servodrift::server
