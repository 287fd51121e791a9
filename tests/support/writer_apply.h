// Test support: run a function on an ingest writer's thread (the store's one
// writer, storage/ingest_writer.h) and wait for its commit.
#pragma once

#include <gtest/gtest.h>

#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <stdexcept>
#include <utility>

#include "storage/ingest_writer.h"
#include "storage/store.h"

namespace servodrift::test_support {

// fn's result once its transaction committed; throws std::runtime_error with
// the commit's message when it did not (a refused submit fails the test).
template <typename T>
T ApplyOnWriter(server::IngestWriter& writer, std::function<T(server::Store&)> fn) {
  auto out = std::make_shared<std::optional<T>>();
  std::promise<server::Status> done;
  auto committed = done.get_future();
  EXPECT_TRUE(writer.TrySubmit([out, fn](server::Store& s) { out->emplace(fn(s)); },
                               [&done](const server::Status& c) { done.set_value(c); }));
  const server::Status c = committed.get();
  if (!c.ok()) throw std::runtime_error(c.error().message);
  return std::move(**out);
}

}  // namespace servodrift::test_support
