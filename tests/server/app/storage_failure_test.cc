// Nothing acknowledged is lost, whatever storage does: one writer per
// database (WriterLock), storage failures retried instead of rejected (the
// writer's degraded state and recovery probe, the TCP {"busy"} retry, the
// feed riding out a full disk, HTTP 503 + Retry-After, temporary hello
// refusals), and simulated power cuts through the fault-injecting VFS
// (tests/support/fault_vfs.h).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "api/api.h"
#include "client/feed.h"
#include "ingest/ingest_server.h"
#include "metrics/metrics.h"
#include "storage/db_check.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "storage/writer_lock.h"
#include "support/fault_vfs.h"
#include "support/temp_dir.h"
#include "support/wait_for.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
using servodrift::test_support::TempDir;
using servodrift::testing::FaultVfs;

constexpr double kT0 = 1.7e9;           // a valid sample time (2023-11)
constexpr auto kRecoveryBound = 5s;     // probe interval 1 s, generous on a loaded machine
constexpr auto kEpisode = 1500ms;       // how long the disk stays full
constexpr double kAngleStepDeg = 1e-3;  // sample values: distinct per index

Sample SampleAt(std::int64_t i) {
  return Sample{kT0 + static_cast<double>(i), kAngleStepDeg * static_cast<double>(i % 1000),
                -kAngleStepDeg * static_cast<double>(i % 777)};
}

// Samples [0, n) as a feed source series.
core::Series SeriesOf(int n) {
  core::Series series;
  for (int i = 0; i < n; ++i) {
    const Sample s = SampleAt(i);
    series.t_s.push_back(s.t_s);
    series.theta_x_deg.push_back(s.theta_x_deg);
    series.theta_y_deg.push_back(s.theta_y_deg);
  }
  return series;
}

using test_support::WaitFor;

// ---------------------------------------------------------------------------
// One writer per database

TEST(WriterLockTest, SecondWriterIsRefusedNamingTheFileAndTheHolder) {
  TempDir dir("servodrift_writer_lock_");
  const std::string db = dir.file("lab.db");
  StoreOptions o;
  o.holder = "servodrift serve";
  auto first = Store::Open(db, o);
  ASSERT_TRUE(first.ok()) << first.error().message;
  auto second = Store::Open(db);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().name(), "database_in_use");
  EXPECT_NE(second.error().message.find(db), std::string::npos) << second.error().message;
  EXPECT_NE(second.error().message.find("pid " + std::to_string(::getpid())), std::string::npos)
      << second.error().message;
  EXPECT_NE(second.error().message.find("servodrift serve"), std::string::npos)
      << second.error().message;
  // Readers work beside the writer.
  auto reader = StoreReader::Open(db);
  ASSERT_TRUE(reader.ok()) << reader.error().message;
  EXPECT_TRUE((*reader)->SchemaVersion().ok());
  // Closing the writer releases the lock.
  first.value().reset();
  EXPECT_TRUE(Store::Open(db).ok());
}

TEST(WriterLockTest, OtherSpellingsOfThePathShareTheLock) {
  TempDir dir("servodrift_writer_lock_");
  std::filesystem::create_directory(dir.path() / "data");
  std::filesystem::create_directory_symlink(dir.path() / "data", dir.path() / "link");
  auto first = Store::Open(dir.file("data/lab.db"));
  ASSERT_TRUE(first.ok()) << first.error().message;
  for (const std::string& other :
       {dir.file("data/./lab.db"), dir.file("link/lab.db"), dir.file("data/../data/lab.db")}) {
    auto second = Store::Open(other);
    ASSERT_FALSE(second.ok()) << other;
    EXPECT_EQ(second.error().name(), "database_in_use") << other;
  }
  // In-memory databases take no lock.
  EXPECT_TRUE(Store::Open(":memory:").ok());
  EXPECT_TRUE(Store::Open(":memory:").ok());
}

// ---------------------------------------------------------------------------
// Storage failures: a Store on the fault VFS behind the real writer, TCP
// listener and HTTP API.

class StorageFailureTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vfs_.SetDiskFull(false);
    StoreOptions o;
    o.vfs = vfs_.name();
    auto store = Store::Open(dir_.file("lab.db"), o);
    ASSERT_TRUE(store.ok()) << store.error().message;
    auto table = (*store)->CreateTable("T1", 45.0);
    ASSERT_TRUE(table.ok());
    table_token_ = table->ingest_token;
    RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto run = (*store)->CreateRun(spec);
    ASSERT_TRUE(run.ok());
    run_ = run->id;
    run_token_ = run->ingest_token;
    IngestWriterOptions wo;
    wo.probe_interval = 200ms;
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_, wo);
  }

  void TearDown() override {
    vfs_.SetDiskFull(false);
    if (api_) api_->Stop();
    if (server_) server_->Shutdown(2000ms);
    server_.reset();
    if (writer_) writer_->Stop();
  }

  void StartIngest(IngestServerOptions o = {}) {
    o.listen = {"127.0.0.1", 0};
    server_ = std::make_unique<IngestServer>(o, writer_.get(), &metrics_);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    port_ = bound->port;
  }

  // Feed options for the listener: the run by its token, or table T1 with
  // gyro `gyro` by the table's token; 30 s to connect.
  FeedOptions FeedToRun() const {
    FeedOptions o = FeedToListener();
    o.hello.run = run_;
    o.hello.token = run_token_;
    return o;
  }
  FeedOptions FeedToTable(const std::string& gyro) const {
    FeedOptions o = FeedToListener();
    o.hello.table = "T1";
    o.hello.gyro = gyro;
    o.hello.token = table_token_;
    o.hello.new_gyro = true;  // a gyro the store does not know yet
    return o;
  }
  FeedOptions FeedToListener() const {
    FeedOptions o;
    o.host = "127.0.0.1";
    o.port = port_;
    o.connect_timeout = 30s;
    return o;
  }

  // Submits one batch of samples [from, from + n) and waits for its outcome.
  core::Result<InsertResult> Insert(std::int64_t from, std::int64_t n) {
    std::vector<Sample> batch;
    for (std::int64_t i = from; i < from + n; ++i) batch.push_back(SampleAt(i));
    auto result = std::make_shared<std::optional<core::Result<InsertResult>>>();
    std::promise<Status> done;
    auto committed = done.get_future();
    if (!writer_->TrySubmit(
            [&, result](Store& s) { result->emplace(s.InsertSamples(run_, batch)); },
            [&](const Status& c) { done.set_value(c); }, batch.size())) {
      return core::Error{core::ErrorCode::kQueueFull, "the writer refused the batch"};
    }
    const Status c = committed.get();
    if (!c) return c.error();
    return std::move(**result);
  }

  std::int64_t Stored() {
    std::int64_t n = -1;
    writer_->WithStore([&](Store& s) {
      auto c = s.reader().CountSamples(run_, TimeRange{});
      if (c) n = *c;
    });
    return n;
  }

  FaultVfs& vfs_ = FaultVfs::Get();
  TempDir dir_{"servodrift_storage_failure_"};
  Metrics metrics_;
  std::unique_ptr<IngestWriter> writer_;
  std::unique_ptr<IngestServer> server_;
  std::unique_ptr<Api> api_;
  std::uint16_t port_ = 0;
  std::int64_t run_ = 0;
  std::string run_token_, table_token_;
};

TEST_F(StorageFailureTest, WriterDegradesOnAFullDiskAndRecoversByItself) {
  ASSERT_TRUE(Insert(0, 100).ok());
  EXPECT_FALSE(writer_->degraded());
  vfs_.SetDiskFull(true);
  // Enough samples to need new WAL frames.
  auto r = Insert(100, 5000);
  ASSERT_FALSE(r.ok());
  EXPECT_TRUE(IsStorageFailure(r.error())) << r.error().name() << ": " << r.error().message;
  EXPECT_TRUE(writer_->degraded());
  const StorageHealth h = writer_->health();
  EXPECT_EQ(h.kind, "full");
  EXPECT_GE(metrics_.StorageErrors("full"), 1u);
  EXPECT_EQ(metrics_.storage_degraded.value(), 1);
  EXPECT_NE(metrics_.RenderPrometheus().find("servodrift_storage_errors_total{kind=\"full\"}"),
            std::string::npos);
  EXPECT_EQ(Stored(), 100);
  // Space returns: the probe notices without any client writing.
  vfs_.SetDiskFull(false);
  EXPECT_TRUE(WaitFor([&] { return !writer_->degraded(); }, kRecoveryBound));
  EXPECT_EQ(metrics_.storage_degraded.value(), 0);
  ASSERT_TRUE(Insert(100, 5000).ok());
  EXPECT_EQ(Stored(), 5100);
}

// A raw TCP client: during the episode the server answers {"busy"}, never an
// error line or an ack; once space returns the ack covers every line.
TEST_F(StorageFailureTest, TcpBatchIsRetriedNotRejected) {
  StartIngest();
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port_);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  std::string in;
  const auto read_message = [&](std::chrono::milliseconds timeout) -> std::optional<ServerMessage> {
    const auto end = std::chrono::steady_clock::now() + timeout;
    std::size_t nl;
    while ((nl = in.find('\n')) == std::string::npos) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          end - std::chrono::steady_clock::now());
      pollfd p{fd, POLLIN, 0};
      if (left.count() <= 0 || ::poll(&p, 1, static_cast<int>(left.count())) <= 0) return {};
      char buf[65536];
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n <= 0) return {};
      in.append(buf, static_cast<std::size_t>(n));
    }
    auto m = ParseServerMessage(std::string_view(in).substr(0, nl));
    in.erase(0, nl + 1);
    EXPECT_TRUE(m.ok());
    return m.ok() ? std::optional<ServerMessage>(*m) : std::nullopt;
  };
  const auto send_all = [&](const std::string& s) {
    ASSERT_EQ(::send(fd, s.data(), s.size(), MSG_NOSIGNAL), static_cast<ssize_t>(s.size()));
  };
  Hello hello;
  hello.run = run_;
  hello.token = run_token_;
  send_all(FormatHello(hello) + "\n");
  auto ok = read_message(5s);
  ASSERT_TRUE(ok && ok->kind == ServerMessage::Kind::kHelloOk);

  vfs_.SetDiskFull(true);
  constexpr int kLines = 3000;
  std::string data;
  for (int i = 0; i < kLines; ++i) {
    const Sample s = SampleAt(i);
    char line[96];
    std::snprintf(line, sizeof line, "%.6f,%.9f,%.9f\n", s.t_s, s.theta_x_deg, s.theta_y_deg);
    data += line;
  }
  send_all(data);
  auto busy = read_message(5s);
  ASSERT_TRUE(busy);
  ASSERT_EQ(busy->kind, ServerMessage::Kind::kBusy) << busy->error;
  EXPECT_NE(busy->error.find("storage unavailable"), std::string::npos) << busy->error;
  ASSERT_TRUE(busy->retry_ms);
  EXPECT_GT(*busy->retry_ms, 0);
  std::this_thread::sleep_for(kEpisode);  // the episode's length: the point of the test
  vfs_.SetDiskFull(false);
  std::int64_t acked_lines = 0;
  int busy_count = 1;
  while (acked_lines < kLines + 1) {
    auto m = read_message(10s);
    ASSERT_TRUE(m) << "no ack after the episode (acked lines " << acked_lines << ")";
    ASSERT_NE(m->kind, ServerMessage::Kind::kLineError) << "line " << m->line << ": " << m->error;
    if (m->kind == ServerMessage::Kind::kBusy) ++busy_count;
    if (m->kind == ServerMessage::Kind::kAck) acked_lines = m->lines;
  }
  EXPECT_GE(busy_count, 2);  // retried during the episode
  EXPECT_EQ(Stored(), kLines);
  ::close(fd);
}

// `feed` (the library behind it) over a disk-full episode: every line ends
// acked, none rejected; the run holds the whole source.
TEST_F(StorageFailureTest, FeedRidesOutADiskFullEpisode) {
  StartIngest();
  constexpr int kSamples = 20000;
  SeriesLineSource source(SeriesOf(kSamples));
  FeedOptions o = FeedToRun();
  vfs_.SetDiskFull(true);
  // The episode lasts kEpisode from the first failure the writer meets.
  std::thread clear([&] {
    WaitFor([&] { return metrics_.StorageErrors("full") > 0; }, 60s);
    std::this_thread::sleep_for(kEpisode);  // the episode's length: the point of the test
    vfs_.SetDiskFull(false);
  });
  const FeedSummary s = RunFeed(o, source);
  clear.join();
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.acked, kSamples);
  EXPECT_EQ(s.rejected(), 0);
  EXPECT_GT(s.busy, 0);
  EXPECT_EQ(Stored(), kSamples);
}

// A hello that needs a write (a table hello opening a new run) during the
// episode is refused for now, with retry_ms; the feed retries it.
TEST_F(StorageFailureTest, HelloThatNeedsAWriteIsRefusedForNowAndRetried) {
  StartIngest();
  vfs_.SetDiskFull(true);
  // Fill the WAL's free frames first, so the run creation needs new space.
  (void)Insert(0, 5000);
  ASSERT_TRUE(writer_->degraded());
  SeriesLineSource source(SeriesOf(100));
  FeedOptions o = FeedToTable("G-NEW");
  struct Notices : FeedObserver {
    void OnNotice(const std::string& text) override {
      std::lock_guard lock(mu);
      all += text + "\n";
    }
    std::mutex mu;
    std::string all;
  } notices;
  const std::uint64_t refused_before = metrics_.ingest_hello_refused.value();
  std::thread clear([&] {
    WaitFor([&] { return metrics_.ingest_hello_refused.value() > refused_before; }, 60s);
    std::this_thread::sleep_for(kEpisode);  // the episode's length: the point of the test
    vfs_.SetDiskFull(false);
  });
  const FeedSummary s = RunFeed(o, source, &notices);
  clear.join();
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(s.acked, 100);
  EXPECT_GT(metrics_.ingest_hello_refused.value(), refused_before);
  EXPECT_NE(notices.all.find("hello refused for now: storage unavailable"), std::string::npos)
      << notices.all;
}

// A table hello whose serial the store refuses is refused for good, with
// the reason: it is no storage failure, so the feed does not wait it out.
TEST_F(StorageFailureTest, HelloWithAnInvalidSerialIsRefusedWithTheReason) {
  StartIngest();
  SeriesLineSource source(SeriesOf(1));
  FeedOptions o = FeedToTable("G\x01");
  const auto t0 = std::chrono::steady_clock::now();
  const FeedSummary s = RunFeed(o, source);
  ASSERT_TRUE(s.error);
  EXPECT_EQ(s.error->name(), "hello_refused");
  EXPECT_NE(s.error->message.find("control character"), std::string::npos) << s.error->message;
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 10s);  // not retried until the timeout
}

// The connection cap reached by clients that never send a hello: the feed
// retries within its connect timeout and gets in once the squatters' hello
// deadline drops them.
TEST_F(StorageFailureTest, FeedRetriesWhenTheConnectionCapIsReached) {
  IngestServerOptions io;
  io.limits.max_connections = 2;
  io.limits.read_timeout = 1000ms;  // the squatters' hello deadline
  StartIngest(io);
  std::vector<int> squatters;
  for (int i = 0; i < 2; ++i) {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port_);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    squatters.push_back(fd);
  }
  ASSERT_TRUE(WaitFor([&] { return metrics_.ingest_connections.value() == 2; }, 2s));
  SeriesLineSource source(SeriesOf(50));
  FeedOptions o = FeedToRun();
  o.connect_timeout = 20s;
  const FeedSummary s = RunFeed(o, source);
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(s.acked, 50);
  for (int fd : squatters) ::close(fd);
}

TEST_F(StorageFailureTest, HttpWritesAnswer503WithRetryAfterAndReadyzSaysWhy) {
  ApiOptions ao;
  ao.admin_token = "admin-token-for-the-storage-failure-test";
  api_ = std::make_unique<Api>(ao, writer_.get(), &metrics_);
  const auto call = [&](const std::string& method, const std::string& target,
                        const std::string& body, const std::string& type = "") {
    Request r = MakeRequest(method, target, body);
    r.headers["authorization"] = "Bearer " + ao.admin_token;
    if (!type.empty()) r.headers["content-type"] = type;
    return api_->Call(std::move(r));
  };
  const auto header = [](const Response& r, const std::string& name) -> std::string {
    for (const auto& [k, v] : r.headers) {
      if (k == name) return v;
    }
    return "";
  };
  std::string csv = "t,theta_x,theta_y\n";
  for (int i = 0; i < 5000; ++i) {
    const Sample s = SampleAt(i);
    csv += std::to_string(s.t_s) + "," + std::to_string(s.theta_x_deg) + "," +
           std::to_string(s.theta_y_deg) + "\n";
  }
  const std::string samples = "/api/v1/runs/" + std::to_string(run_) + "/samples";
  vfs_.SetDiskFull(true);
  Response r = call("POST", samples, csv, "text/csv");
  EXPECT_EQ(r.status, 503) << r.body;
  EXPECT_NE(r.body.find("storage_unavailable"), std::string::npos) << r.body;
  EXPECT_FALSE(header(r, "Retry-After").empty());
  // Other writes are refused clearly while degraded.
  r = call("POST", "/api/v1/tables", R"({"name":"T2","latitude_deg":10})", "application/json");
  EXPECT_EQ(r.status, 503) << r.body;
  EXPECT_NE(r.body.find("storage_unavailable"), std::string::npos) << r.body;
  r = call("GET", "/readyz", "");
  EXPECT_EQ(r.status, 503) << r.body;
  EXPECT_NE(r.body.find("full"), std::string::npos) << r.body;
  EXPECT_EQ(Stored(), 0);
  vfs_.SetDiskFull(false);
  ASSERT_TRUE(WaitFor([&] { return call("GET", "/readyz", "").status == 200; }, kRecoveryBound));
  r = call("POST", samples, csv, "text/csv");
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(Stored(), 5000);
}

// ---------------------------------------------------------------------------
// Simulated power cuts: ingest through the real writer with acknowledgements,
// cut the power after a random number of file operations, undo what was not
// synced (all of it, or a torn subset), reopen, and check that every
// acknowledged sample is there with its value and that the database is
// intact. The database carries over from cut to cut.

constexpr int kPowerCuts = 300;
constexpr int kBatchesPerCut = 8;
constexpr int kMaxBatchSamples = 100;
constexpr int kWalCheckpointPages = 8;
constexpr auto kCommitWait = 30s;
// At least this many samples a cut on average must end acknowledged, or the
// cuts fell mostly before anything could be (a vacuous pass).
constexpr std::size_t kMinAckedPerCut = 20;

TEST(PowerCutTest, EveryAcknowledgedSampleSurvivesHundredsOfCuts) {
  FaultVfs& vfs = FaultVfs::Get();
  TempDir dir("servodrift_power_cut_");
  const std::string db = dir.file("lab.db");
  std::int64_t run = 0;
  {
    auto store = Store::Open(db);
    ASSERT_TRUE(store.ok());
    ASSERT_TRUE((*store)->CreateTable("T1", 45.0).ok());
    RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto created = (*store)->CreateRun(spec);
    ASSERT_TRUE(created.ok());
    run = created->id;
  }
  std::mt19937_64 rng(20261217);
  std::map<std::int64_t, Sample> acked;  // by TimeKeyUs: every sample acked so far
  std::int64_t next_index = 0, torn_cuts = 0, undone_writes = 0;
  // Cut 0 runs its batches to the end: the file operations of a whole round
  // bound where later cuts fall.
  std::uint64_t ops_per_round = 0;
  std::size_t stored_total = 0;
  for (int cut = 0; cut < kPowerCuts; ++cut) {
    StoreOptions o;
    o.vfs = vfs.name();
    // Small: checkpoints and WAL restarts happen inside a round, so cuts land
    // in them too.
    o.wal_autocheckpoint_pages = kWalCheckpointPages;
    auto store = Store::Open(db, o);
    ASSERT_TRUE(store.ok()) << "cut " << cut << ": " << store.error().message;
    const std::uint64_t ops_before = vfs.ops();
    if (cut > 0) {
      vfs.CrashAfter(std::uniform_int_distribution<std::uint64_t>(0, ops_per_round)(rng));
    }
    auto writer = std::make_unique<IngestWriter>(std::move(store).value());
    std::vector<Sample> acked_now;  // written by the writer thread, read after Stop
    for (int b = 0; b < kBatchesPerCut; ++b) {
      const int n = std::uniform_int_distribution<int>(1, kMaxBatchSamples)(rng);
      auto batch = std::make_shared<std::vector<Sample>>();
      // Mostly new samples, some resent ones (a client resending its window).
      for (int i = 0; i < n; ++i) batch->push_back(SampleAt(next_index++));
      if (next_index > 50 && b % 4 == 3) batch->push_back(SampleAt(next_index - 50));
      auto result = std::make_shared<std::optional<core::Result<InsertResult>>>();
      std::promise<void> done;
      std::future<void> committed = done.get_future();
      ASSERT_TRUE(writer->TrySubmit(
          [batch, result, run](Store& s) { result->emplace(s.InsertSamples(run, *batch)); },
          [&, batch, result](const Status& c) {
            // A commit counts as acknowledged only if it returned while the
            // power was on: its syncs all happened before the cut.
            if (c && *result && **result && !vfs.frozen()) {
              acked_now.insert(acked_now.end(), batch->begin(), batch->end());
            }
            done.set_value();
          },
          batch->size()));
      // One group commit per batch, whatever the machine's speed, so the file
      // operations of a round (where the cut falls) are the same every round.
      ASSERT_EQ(committed.wait_for(kCommitWait), std::future_status::ready);
    }
    writer->Stop();
    writer.reset();  // closes the database (its last writes go nowhere either)
    const bool crashed = vfs.frozen();
    vfs.Freeze();  // a cut after the last batch if the countdown did not reach 0
    for (const Sample& s : acked_now) acked[TimeKeyUs(s.t_s)] = s;
    // The writer (and its Store) is gone; undo what was not synced.
    const bool torn = std::bernoulli_distribution(0.5)(rng);
    torn_cuts += torn;
    const std::uint64_t ops_now = vfs.ops();
    undone_writes += static_cast<std::int64_t>(vfs.Recover(rng, torn ? 0.5 : 0.0));
    if (!crashed) ops_per_round = std::max<std::uint64_t>(ops_per_round, ops_now - ops_before);

    auto reopened = Store::Open(db);
    ASSERT_TRUE(reopened.ok()) << "cut " << cut << ": " << reopened.error().message;
    auto check = CheckDatabase(db, CheckDepth::kFull);
    ASSERT_TRUE(check.ok()) << "cut " << cut << ": " << check.error().message;
    ASSERT_TRUE(check->ok) << "cut " << cut << ": "
                           << (check->problems.empty() ? "" : check->problems.front());
    auto series = (*reopened)->reader().LoadSeries(run, TimeRange{});
    ASSERT_TRUE(series.ok()) << series.error().message;
    // Both in time order: walk them together.
    std::size_t i = 0;
    for (const auto& [key, s] : acked) {
      while (i < series->size() && TimeKeyUs(series->t_s[i]) < key) ++i;
      ASSERT_TRUE(i < series->size() && TimeKeyUs(series->t_s[i]) == key)
          << "cut " << cut << ": acknowledged sample t=" << s.t_s << " lost";
      ASSERT_EQ(series->theta_x_deg[i], s.theta_x_deg) << "cut " << cut;
      ASSERT_EQ(series->theta_y_deg[i], s.theta_y_deg) << "cut " << cut;
    }
    stored_total = series->size();
    // The run's summary agrees with its blocks.
    auto info = (*reopened)->reader().GetRun(run);
    ASSERT_TRUE(info.ok());
    ASSERT_EQ(info->samples, static_cast<std::int64_t>(series->size())) << "cut " << cut;
  }
  std::printf(
      "power cuts: %d (%lld torn), %lld unsynced writes undone; %zu samples acknowledged, all "
      "present with their values; %zu stored of %lld submitted; cut points drawn from 0..%llu "
      "file operations\n",
      kPowerCuts, static_cast<long long>(torn_cuts), static_cast<long long>(undone_writes),
      acked.size(), stored_total, static_cast<long long>(next_index),
      static_cast<unsigned long long>(ops_per_round));
  EXPECT_GT(undone_writes, 0);  // the cuts did hit unsynced data
  EXPECT_GT(acked.size(), kMinAckedPerCut * kPowerCuts);
}

}  // namespace
}  // namespace servodrift::server
