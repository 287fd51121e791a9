// A test fixture: the HTTP API's handlers on an in-memory store, called
// directly (no socket). Tests derive from it and add their own data.
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>

#include "api/api.h"
#include "metrics/metrics.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"

namespace servodrift::test_support {

inline constexpr char kAdminToken[] =
    "3c8e1f0a7b2d4c6e9a5f1b3d7e0c2a4f6b8d0e2c4a6f8b1d3e5c7a9f0b2d4e6a";

class ApiFixture : public ::testing::Test {
 protected:
  void SetUp() override { SetUpWith(server::ApiOptions{}); }

  // SetUp with options of the test's own (the admin token is set here).
  void SetUpWith(server::ApiOptions o) {
    auto store = server::Store::Open(":memory:");
    ASSERT_TRUE(store.ok()) << store.error().message;
    writer_ = std::make_unique<server::IngestWriter>(std::move(store).value(), &metrics_);
    o.admin_token = kAdminToken;
    api_ = std::make_unique<server::Api>(o, writer_.get(), &metrics_);
  }
  void TearDown() override {
    api_->Stop();
    writer_->Stop();
  }

  // One request: method, target, body, bearer token (default the admin
  // token; "" for none) and content type ("" for none).
  server::Response Call(const std::string& method, const std::string& target,
                        const std::string& body = "", const std::string& token = kAdminToken,
                        const std::string& type = "") {
    server::Request r = server::MakeRequest(method, target, body);
    if (!token.empty()) r.headers["authorization"] = "Bearer " + token;
    if (!type.empty()) r.headers["content-type"] = type;
    return api_->Call(std::move(r));
  }

  static nlohmann::json Body(const server::Response& r) { return nlohmann::json::parse(r.body); }

  server::Metrics metrics_;
  std::unique_ptr<server::IngestWriter> writer_;
  std::unique_ptr<server::Api> api_;
};

}  // namespace servodrift::test_support
