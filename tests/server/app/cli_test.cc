// The real `servodrift` binary, run as users run it (SERVODRIFT_BINARY):
// simulate → fit round trips, error exits, formats, stdin.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "support/process.h"

namespace {

using nlohmann::json;
namespace fs = std::filesystem;

using Output = servodrift::test_support::ShellOutput;

// Tolerances of the round trips (simulate with a known truth, fit, compare),
// named for what they bound.
constexpr double kNoiseStdRelTol = 0.03;     // residual std / simulated encoder noise − 1
constexpr double kMeanResidualArcsec = 1.0;  // |mean residual|, ″
constexpr double kOmegaRatioTol = 3e-5;      // identified ωd / true ωd − 1
constexpr double kAmplitudeTolDeg = 1e-3;    // α2, β0 against the truth, °
constexpr double kDriftTolDegPerH = 1e-4;    // a0 against the truth, °/h

std::string ReadFile(const fs::path& p) {
  return servodrift::test_support::ReadWholeFile(p.string());
}

class CliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    char tmpl[] = "/tmp/servodrift_cli_test_XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = new fs::path(tmpl);
    // One paper-preset campaign shared by the tests.
    const Output o = Run("simulate --preset paper --seed 7 --out " + Path("paper.csv") +
                         " --truth " + Path("paper_truth.json"));
    ASSERT_EQ(o.exit_code, 0) << o.err;
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*dir_, ec);
    delete dir_;
    dir_ = nullptr;
  }

  static std::string Path(const std::string& name) { return (*dir_ / name).string(); }

  // Runs `servodrift <args>` through the shell; stdout and stderr captured.
  static Output Run(const std::string& args, const std::string& stdin_from = "") {
    std::string cmd = std::string("'") + SERVODRIFT_BINARY + "' " + args;
    if (!stdin_from.empty()) cmd = "cat '" + stdin_from + "' | " + cmd;
    return servodrift::test_support::RunShell(cmd, Path("stderr.txt"));
  }

  static void Write(const std::string& name, const std::string& text) {
    std::ofstream(Path(name), std::ios::binary) << text;
  }

  static fs::path* dir_;
};
fs::path* CliTest::dir_ = nullptr;

TEST_F(CliTest, Version) {
  const Output o = Run("--version");
  EXPECT_EQ(o.exit_code, 0);
  EXPECT_NE(o.out.find(SERVODRIFT_VERSION), std::string::npos) << o.out;
}

TEST_F(CliTest, UsageErrorsExitOne) {
  EXPECT_EQ(Run("").exit_code, 1);                          // no subcommand
  EXPECT_EQ(Run("frobnicate").exit_code, 1);                // unknown subcommand
  EXPECT_EQ(Run("fit").exit_code, 1);                       // missing FILE
  EXPECT_EQ(Run("fit x.csv --method magic").exit_code, 1);  // bad choice
  EXPECT_EQ(Run("fit x.csv --fit-h -3").exit_code, 1);      // out of range
  EXPECT_EQ(Run("simulate --rate-hz 1000").exit_code, 1);
  const Output o = Run("simulate --preset paper --generator servo");  // exclusive
  EXPECT_EQ(o.exit_code, 1);
  EXPECT_FALSE(o.err.empty());
}

TEST_F(CliTest, HelpNamesUnits) {
  const Output fit = Run("fit --help");
  EXPECT_EQ(fit.exit_code, 0);
  for (const char* s : {"--method", "--warmup-h", "--format", "--limit-std-inner", "hours", "″"}) {
    EXPECT_NE(fit.out.find(s), std::string::npos) << s << "\n" << fit.out;
  }
  const Output sim = Run("simulate --help");
  EXPECT_EQ(sim.exit_code, 0);
  for (const char* s : {"--days", "--rate-hz", "--a0", "°/h", "°/√h", "--noise-x", "--preset",
                        "--truth", "rad/s"}) {
    EXPECT_NE(sim.out.find(s), std::string::npos) << s << "\n" << sim.out;
  }
}

TEST_F(CliTest, SimulateWritesCsvAndTruth) {
  const std::string csv = ReadFile(Path("paper.csv"));
  EXPECT_EQ(csv.rfind("t,theta_x,theta_y\n", 0), 0u);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 3 * 86400 + 1);  // 3 days at 1 Hz
  const json truth = json::parse(ReadFile(Path("paper_truth.json")));
  EXPECT_EQ(truth["generator"], "model");
  EXPECT_DOUBLE_EQ(truth["model"]["alpha2_deg"].get<double>(), 1.9897);
  EXPECT_DOUBLE_EQ(truth["sampling"]["noise_y_arcsec"].get<double>(), 7.45);
  EXPECT_EQ(truth["samples"], 3 * 86400);
}

TEST_F(CliTest, SimulateToStdoutMatchesOut) {
  const Output o = Run("simulate --days 0.5 --seed 3");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  ASSERT_EQ(Run("simulate --days 0.5 --seed 3 --out " + Path("half.csv")).exit_code, 0);
  EXPECT_EQ(o.out, ReadFile(Path("half.csv")));
}

TEST_F(CliTest, FitRoundTripRecoversPaperNoise) {
  const Output o = Run("fit " + Path("paper.csv"));
  ASSERT_EQ(o.exit_code, 0) << o.err << o.out;
  const json j = json::parse(o.out);
  EXPECT_EQ(j["method"], "refined");
  EXPECT_NEAR(j["residuals"]["inner"]["std_arcsec"].get<double>(), 2.01, kNoiseStdRelTol * 2.01);
  EXPECT_NEAR(j["residuals"]["outer"]["std_arcsec"].get<double>(), 7.45, kNoiseStdRelTol * 7.45);
  EXPECT_LT(std::fabs(j["residuals"]["inner"]["mean_arcsec"].get<double>()), kMeanResidualArcsec);
  EXPECT_LT(std::fabs(j["residuals"]["outer"]["mean_arcsec"].get<double>()), kMeanResidualArcsec);
  EXPECT_NEAR(j["model"]["omega_d_over_sidereal"].get<double>(), 1.0, kOmegaRatioTol);
  const json truth = json::parse(ReadFile(Path("paper_truth.json")));
  // The truth's model t0 is the default fit-window start: α, β compare directly.
  EXPECT_NEAR(j["model"]["inner"]["alpha2_deg"].get<double>(),
              truth["model"]["alpha2_deg"].get<double>(), kAmplitudeTolDeg);
  EXPECT_NEAR(j["model"]["outer"]["beta0_deg"].get<double>(),
              truth["model"]["beta0_deg"].get<double>(), kAmplitudeTolDeg);
  EXPECT_EQ(j["verdict"]["result"], "pass");
  EXPECT_EQ(j["software"]["name"], "servodrift");
  EXPECT_EQ(o.out.find("NaN"), std::string::npos);
}

TEST_F(CliTest, FitFromStdinEqualsFile) {
  const Output file = Run("fit " + Path("paper.csv") + " --compact");
  const Output pipe = Run("fit - --compact", Path("paper.csv"));
  ASSERT_EQ(pipe.exit_code, 0) << pipe.err;
  EXPECT_EQ(pipe.out, file.out);
  EXPECT_EQ(std::count(pipe.out.begin(), pipe.out.end(), '\n'), 1);  // one line
}

TEST_F(CliTest, FitTableFormat) {
  const Output o = Run("fit " + Path("paper.csv") + " --format table");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  for (const char* s : {"Table 1", "inner axis", "outer axis", "α2", "β2", "ωd/ωe", "a0", "b2",
                        "Verdict", "PASS"}) {
    EXPECT_NE(o.out.find(s), std::string::npos) << s << "\n" << o.out;
  }
}

TEST_F(CliTest, CompareShowsBothMethods) {
  const Output o = Run("compare " + Path("paper.csv"));
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_NE(o.out.find("paper vs refined"), std::string::npos) << o.out;
  EXPECT_NE(o.out.find("paper mean (″)"), std::string::npos) << o.out;
  EXPECT_NE(o.out.find("refined std (″)"), std::string::npos) << o.out;
  // The random-drift (Allan) rows do not depend on the method: printed once.
  const std::size_t arw = o.out.find("angle random walk, inner / outer");
  ASSERT_NE(arw, std::string::npos) << o.out;
  EXPECT_EQ(o.out.find("angle random walk, inner / outer", arw + 1), std::string::npos) << o.out;
  EXPECT_LT(o.out.find("Equal for every method (paper vs refined)"), arw) << o.out;

  const Output both = Run("fit " + Path("paper.csv") + " --method both");
  ASSERT_EQ(both.exit_code, 0) << both.err;
  const json j = json::parse(both.out);
  EXPECT_EQ(j["paper"]["method"], "paper");
  EXPECT_EQ(j["refined"]["method"], "refined");
}

TEST_F(CliTest, BadCsvExitsTwoWithJsonErrorNamingTheLine) {
  Write("bad.csv", "t,theta_x,theta_y\r\n1767225600,0.1,0.2\r\n\r\n1767225601,0.1x,0.2\r\n");
  const Output o = Run("fit " + Path("bad.csv"));
  EXPECT_EQ(o.exit_code, 2);
  const json j = json::parse(o.out);
  EXPECT_EQ(j["error"]["code"], "bad_row");
  EXPECT_EQ(j["error"]["message"], "line 4: bad number in column theta_x: '0.1x'");

  // Table format: nothing on stdout, the message on stderr.
  const Output t = Run("fit " + Path("bad.csv") + " --format table");
  EXPECT_EQ(t.exit_code, 2);
  EXPECT_TRUE(t.out.empty()) << t.out;
  EXPECT_NE(t.err.find("line 4"), std::string::npos) << t.err;
}

TEST_F(CliTest, MissingColumnAndMissingFile) {
  Write("nohdr.csv", "t,theta_x\n1,2\n");
  const Output o = Run("fit " + Path("nohdr.csv"));
  EXPECT_EQ(o.exit_code, 2);
  EXPECT_EQ(json::parse(o.out)["error"]["code"], "bad_header");

  const Output m = Run("fit " + Path("does_not_exist.csv"));
  EXPECT_EQ(m.exit_code, 2);
  EXPECT_EQ(json::parse(m.out)["error"]["code"], "io");
}

TEST_F(CliTest, UnfittableWindowExitsTwo) {
  // One day: the evaluation window (day 3) is empty, the fit window too.
  // Below the minimum coverage that is a result (insufficient_data, exit 0);
  // with none required, the fit is tried and fails.
  ASSERT_EQ(Run("simulate --days 1 --out " + Path("short.csv")).exit_code, 0);
  const Output uncovered = Run("fit " + Path("short.csv"));
  EXPECT_EQ(uncovered.exit_code, 0) << uncovered.out << uncovered.err;
  EXPECT_EQ(json::parse(uncovered.out)["verdict"]["result"], "insufficient_data");
  const Output o = Run("fit " + Path("short.csv") + " --min-coverage 0");
  EXPECT_EQ(o.exit_code, 2) << o.out;
  const json j = json::parse(o.out);
  ASSERT_TRUE(j.contains("error")) << o.out;
  EXPECT_TRUE(j["error"]["code"].is_string());
  EXPECT_FALSE(j["error"]["message"].get<std::string>().empty());
}

TEST_F(CliTest, ServoGeneratorRoundTrip) {
  ASSERT_EQ(Run("simulate --generator servo --seed 11 --out " + Path("servo.csv") + " --truth " +
                Path("servo_truth.json"))
                .exit_code,
            0);
  const json truth = json::parse(ReadFile(Path("servo_truth.json")));
  EXPECT_EQ(truth["generator"], "servo");
  ASSERT_TRUE(truth["oscillator"]["omega_d_rad_s"].is_number());
  const Output o = Run("fit " + Path("servo.csv") + " --limit-trend-inner 0.01");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  const json j = json::parse(o.out);
  EXPECT_NEAR(j["residuals"]["inner"]["std_arcsec"].get<double>(), 2.01, kNoiseStdRelTol * 2.01);
  EXPECT_NEAR(j["residuals"]["outer"]["std_arcsec"].get<double>(), 7.45, kNoiseStdRelTol * 7.45);
  EXPECT_NEAR(j["model"]["omega_d_rad_s"].get<double>() /
                  truth["oscillator"]["omega_d_rad_s"].get<double>(),
              1.0, kOmegaRatioTol);
  EXPECT_NEAR(j["drift"]["a0_deg_per_h"].get<double>(),
              truth["servo"]["a0_deg_per_h"].get<double>(), kDriftTolDegPerH);
  EXPECT_DOUBLE_EQ(j["verdict"]["limits"]["trend_inner_abs_deg_per_h"].get<double>(), 0.01);
}

// A dashboard directory that is missing (or not built) stops `serve` at
// start-up with the reason, before it opens the database or listens.
TEST_F(CliTest, ServeWithBadWebRootExitsOne) {
  fs::create_directories(Path("unbuilt"));
  for (const std::string& root : {Path("no-such-dir"), Path("unbuilt")}) {
    const Output o =
        Run("serve --db '" + Path("web.db") +
            "' --http-listen 127.0.0.1:0 --ingest-listen 127.0.0.1:0 --web-root '" + root + "'");
    EXPECT_EQ(o.exit_code, 1) << o.err;
    EXPECT_NE(o.err.find("web_root " + root), std::string::npos) << o.err;
    EXPECT_EQ(o.err.find("listening"), std::string::npos) << o.err;
    EXPECT_FALSE(fs::exists(Path("web.db"))) << "the database was opened before the check";
  }
}

TEST_F(CliTest, UnwritableOutputExitsTwo) {
  const Output o = Run("simulate --days 0.1 --out /nonexistent/dir/x.csv");
  EXPECT_EQ(o.exit_code, 2);
  EXPECT_NE(o.err.find("/nonexistent/dir/x.csv"), std::string::npos) << o.err;
}

// A listener that cannot bind stops `serve` in the one stop order, with every
// part started so far (scheduler, nightly reporter, HTTP) stopped: it exits 2
// naming the address instead of hanging or crashing, whichever port is taken.
TEST_F(CliTest, ServeWithAPortInUseExitsTwoNamingIt) {
  const int held = ::socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(held, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(held, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  ASSERT_EQ(::listen(held, 1), 0);
  socklen_t len = sizeof addr;
  ASSERT_EQ(::getsockname(held, reinterpret_cast<sockaddr*>(&addr), &len), 0);
  const std::string taken = "127.0.0.1:" + std::to_string(ntohs(addr.sin_port));
  for (const char* which : {"--ingest-listen", "--http-listen"}) {
    const std::string other =
        std::string(which) == "--http-listen" ? "--ingest-listen" : "--http-listen";
    // `timeout`: a hang on the failed start is exit 124, not a stuck test.
    const Output o = servodrift::test_support::RunShell(
        "SERVODRIFT_ADMIN_TOKEN=9f2c4e7a1b3d5f60718293a4b5c6d7e8f90a1b2c3d4e5f6071829304a5b6c7d8 "
        "timeout 60 '" +
            std::string(SERVODRIFT_BINARY) + "' serve --db " + Path("port_in_use.db") + " " +
            which + " " + taken + " " + other + " 127.0.0.1:0",
        Path("stderr.txt"));
    EXPECT_EQ(o.exit_code, 2) << which << "\n" << o.err;
    EXPECT_NE(o.err.find(taken), std::string::npos) << which << "\n" << o.err;
    EXPECT_EQ(o.err.find("listening http="), std::string::npos) << which << "\n" << o.err;
  }
  ::close(held);
}

}  // namespace
