// Test support: a store's ingest writer and an ingest listener on a free
// loopback port, for tests that feed a run end to end. Stop() (also on
// destruction) shuts the listener down and stops the writer, in that order.
#pragma once

#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <utility>

#include "ingest/ingest_server.h"
#include "metrics/metrics.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"

namespace servodrift::test_support {

class LoopbackIngest {
 public:
  ~LoopbackIngest() { Stop(); }

  // Takes the store; fails the calling test when the listener cannot bind.
  void Start(std::unique_ptr<server::Store> store, server::Metrics* metrics) {
    writer_ = std::make_unique<server::IngestWriter>(std::move(store), metrics);
    server::IngestServerOptions io;
    io.listen = {"127.0.0.1", 0};
    server_ = std::make_unique<server::IngestServer>(io, writer_.get(), metrics);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    port_ = bound->port;
  }

  void Stop() {
    if (server_) server_->Shutdown(std::chrono::milliseconds(2000));
    server_.reset();
    if (writer_) writer_->Stop();
  }

  server::IngestWriter& writer() { return *writer_; }
  std::uint16_t port() const { return port_; }

 private:
  std::unique_ptr<server::IngestWriter> writer_;
  std::unique_ptr<server::IngestServer> server_;
  std::uint16_t port_ = 0;
};

}  // namespace servodrift::test_support
