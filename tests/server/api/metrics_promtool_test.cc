// GET /metrics of a service with a run, a fit and rejected lines, checked by
// `promtool check metrics` (Debian's prometheus package); the example alert
// rules (deploy/prometheus/alerts.yml) by `promtool check rules`; and the
// Grafana dashboard (deploy/grafana/servodrift.json) and the rules refer only
// to metrics the service exports. Skipped when promtool is absent.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include "core/simulator.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

struct ShellResult {
  int status = -1;
  std::string output;
};

// Runs a shell command, stdout and stderr together.
ShellResult Shell(const std::string& command) {
  ShellResult r;
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) r.output.append(buf, n);
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

bool HavePromtool() { return Shell("command -v promtool").status == 0; }

std::string ReadFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The metric families of an exposition text (its `# TYPE` lines).
std::set<std::string> Families(const std::string& text) {
  std::set<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("# TYPE ", 0) != 0) continue;
    out.insert(line.substr(7, line.find(' ', 7) - 7));
  }
  return out;
}

// The servodrift_* and process_* names an expression text uses, with a
// histogram's _bucket / _sum / _count suffix taken off.
std::set<std::string> NamesUsed(const std::string& text) {
  std::set<std::string> out;
  static const std::regex kName(R"(\b((servodrift|process)_[a-z_]+))");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), kName);
       it != std::sregex_iterator(); ++it) {
    std::string n = (*it)[1];
    for (const char* suffix : {"_bucket", "_sum", "_count"}) {
      const std::string s(suffix);
      if (n.size() > s.size() && n.compare(n.size() - s.size(), s.size(), s) == 0) {
        n.resize(n.size() - s.size());
        break;
      }
    }
    out.insert(n);
  }
  return out;
}

class MetricsPromtoolTest : public test_support::ApiFixture {
 protected:
  // A run with three days of 0.1 Hz samples, two bad lines, and one fit.
  void MakeRunWithFitAndRejection() {
    ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T \"1\"", "latitude_deg": 45})").status,
              201);
    Response r = Call("POST", "/api/v1/runs",
                      R"({"gyro": "G-1", "table": "T \"1\"", "plan": {"warmup_h": 24,
                          "fit_h": 24, "eval_h": 24}})");
    ASSERT_EQ(r.status, 201) << r.body;
    run_ = Body(r)["id"];
    const std::string token = Body(r)["ingest_token"];
    core::SamplingOptions s;
    s.start_unix_s = std::floor(NowUnixSeconds() / 86400.0) * 86400.0 - 5 * 86400.0;
    s.days = 3;
    s.rate_hz = 0.1;
    s.noise_x_arcsec = 2;
    s.noise_y_arcsec = 7;
    core::ModelFormOptions m;
    m.t0_unix_s = s.start_unix_s + 86400.0;
    auto series = core::SimulateModelForm(s, m);
    ASSERT_TRUE(series.ok()) << series.error().message;
    std::string body = "t,theta_x,theta_y\n";
    char line[128];
    for (std::size_t i = 0; i < series->size(); ++i) {
      std::snprintf(line, sizeof line, "%.6f,%.9f,%.9f\n", series->t_s[i], series->theta_x_deg[i],
                    series->theta_y_deg[i]);
      body += line;
    }
    body += "not,a,number\n";
    std::snprintf(line, sizeof line, "%.6f,95,0\n", series->t_s.back() + 10);  // |θ| > 90°
    body += line;
    const std::string url = "/api/v1/runs/" + std::to_string(run_);
    Response in = Call("POST", url + "/samples", body, token, "text/csv");
    ASSERT_EQ(in.status, 400) << in.body.substr(0, 300);
    ASSERT_EQ(Body(in)["rejected_total"], 2);
    Response f = Call("POST", url + "/fits", R"({"method": "refined"})");
    ASSERT_EQ(f.status, 201) << f.body.substr(0, 300);
    // A wrong bearer token: an authentication failure.
    ASSERT_EQ(Call("POST", "/api/v1/tables", "{}", std::string(64, 'a')).status, 401);
  }

  std::int64_t run_ = 0;
};

TEST_F(MetricsPromtoolTest, RealMetricsPassPromtoolAndCarryTheNewFamilies) {
  if (!HavePromtool()) GTEST_SKIP() << "promtool not installed (Debian package prometheus)";
  ASSERT_NO_FATAL_FAILURE(MakeRunWithFitAndRejection());
  Response m = Call("GET", "/metrics", "", "");
  ASSERT_EQ(m.status, 200);
  const std::string& text = m.body;

  const std::string labels =
      "{run=\"" + std::to_string(run_) + "\",table=\"T \\\"1\\\"\",gyro=\"G-1\"}";
  EXPECT_NE(text.find("servodrift_run_last_sample_age_seconds" + labels + " "), std::string::npos)
      << text;
  EXPECT_NE(text.find("servodrift_run_stalled" + labels + " 0\n"), std::string::npos);
  EXPECT_NE(text.find("servodrift_runs_open 1\n"), std::string::npos);
  EXPECT_NE(text.find("servodrift_fit_duration_seconds_count 1\n"), std::string::npos);
  EXPECT_NE(text.find("servodrift_samples_rejected_total{reason=\"parse\"} 1\n"),
            std::string::npos);
  EXPECT_NE(text.find("servodrift_samples_rejected_total{reason=\"invalid\"} 1\n"),
            std::string::npos);
  EXPECT_NE(text.find("servodrift_auth_failures_total{reason=\"bad_token\"} 1\n"),
            std::string::npos);
  EXPECT_TRUE(
      std::regex_search(text, std::regex("\nservodrift_build_info\\{version=\"[^\"]+\"\\} 1\n")))
      << "build_info";
  for (const char* name : {"process_resident_memory_bytes", "process_cpu_seconds_total",
                           "process_open_fds", "process_start_time_seconds"}) {
    EXPECT_NE(text.find(std::string("\n") + name + " "), std::string::npos) << name;
  }

  const auto dir =
      std::filesystem::temp_directory_path() / ("sd_promtool_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto file = dir / "metrics.txt";
  std::ofstream(file, std::ios::binary) << text;
  const ShellResult check = Shell("promtool check metrics < '" + file.string() + "'");
  EXPECT_EQ(check.status, 0) << check.output;
  EXPECT_EQ(check.output, "") << "promtool lint findings";
  std::filesystem::remove_all(dir);
}

TEST_F(MetricsPromtoolTest, AlertRulesAndDashboardUseExportedMetrics) {
  if (!HavePromtool()) GTEST_SKIP() << "promtool not installed (Debian package prometheus)";
  const std::filesystem::path root = SERVODRIFT_SOURCE_DIR;
  const auto rules = root / "deploy/prometheus/alerts.yml";
  const ShellResult check = Shell("promtool check rules '" + rules.string() + "'");
  EXPECT_EQ(check.status, 0) << check.output;
  EXPECT_NE(check.output.find("SUCCESS"), std::string::npos) << check.output;

  ASSERT_NO_FATAL_FAILURE(MakeRunWithFitAndRejection());
  const std::set<std::string> exported = Families(Call("GET", "/metrics", "", "").body);
  ASSERT_TRUE(exported.count("servodrift_run_stalled"));

  std::set<std::string> used = NamesUsed(ReadFile(rules));
  const json dash = json::parse(ReadFile(root / "deploy/grafana/servodrift.json"));
  ASSERT_TRUE(dash.contains("panels"));
  std::size_t exprs = 0;
  for (const json& panel : dash["panels"]) {
    for (const json& target : panel.value("targets", json::array())) {
      const std::string e = target.value("expr", "");
      ASSERT_FALSE(e.empty()) << panel.dump();
      ++exprs;
      for (const std::string& n : NamesUsed(e)) used.insert(n);
    }
  }
  EXPECT_GE(exprs, 10u);
  for (const std::string& n : NamesUsed(dash["templating"].dump())) used.insert(n);
  ASSERT_FALSE(used.empty());
  for (const std::string& n : used) {
    EXPECT_TRUE(exported.count(n)) << n << " is used by deploy/ but not exported";
  }
}

}  // namespace
}  // namespace servodrift::server
