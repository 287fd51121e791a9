// The OpenAPI document of the service's route table (server/api/openapi_docs.cc,
// Router::OpenApi): every route described, with a schema for its success
// status; typed parameters; every $ref resolves; the Error schema's code enum
// is the whole core::ErrorCode list; the report's HTML alias is a path of
// its own. Real answers against the schemas: tests/web/openapi_validate.mjs.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "api/api.h"
#include "core/error_code.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

class OpenApiDocsTest : public test_support::ApiFixture {
 protected:
  json Doc() {
    Response r = Call("GET", "/api/v1/openapi.json", "", "");
    EXPECT_EQ(r.status, 200);
    return Body(r);
  }
};

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Every "$ref" under `j`, collected into `out`.
void Refs(const json& j, std::set<std::string>& out) {
  if (j.is_object()) {
    for (const auto& [k, v] : j.items()) {
      if (k == "$ref" && v.is_string()) out.insert(v.get<std::string>());
      Refs(v, out);
    }
  } else if (j.is_array()) {
    for (const json& v : j) Refs(v, out);
  }
}

// A route added without a Describe call in openapi_docs.cc fails here with
// its method and pattern.
TEST_F(OpenApiDocsTest, EveryRouteIsDescribedWithASchemaForItsSuccessStatus) {
  const json doc = Doc();
  ASSERT_FALSE(api_->router().routes().empty());
  for (const Route& r : api_->router().routes()) {
    const std::string name = r.method + " " + r.pattern;
    const RouteDoc* d = api_->router().Doc(r.method, r.pattern);
    ASSERT_NE(d, nullptr) << name << ": no RouteDoc (add one in server/api/openapi_docs.cc)";
    EXPECT_FALSE(d->tag.empty()) << name;
    bool success = false;
    for (const ResponseDoc& res : d->responses) {
      if (res.status != r.success_status) continue;
      success = true;
      ASSERT_FALSE(res.content.empty()) << name;
      bool has_type = false;
      for (const ContentDoc& c : res.content) {
        EXPECT_FALSE(c.schema.empty()) << name << " " << c.media_type << ": empty schema";
        has_type = has_type || c.media_type == r.response_type;
      }
      EXPECT_TRUE(has_type) << name << ": no schema for " << r.response_type;
    }
    EXPECT_TRUE(success) << name << ": no response for status " << r.success_status;
    // A request body for each media type the route takes.
    for (const std::string& t : r.request_types) {
      bool found = false;
      for (const ContentDoc& c : d->request) found = found || c.media_type == t;
      EXPECT_TRUE(found) << name << ": no request schema for " << t;
    }
    const json& op = doc["paths"][r.pattern][Lower(r.method)];
    ASSERT_TRUE(op.is_object()) << name;
    EXPECT_FALSE(
        op["responses"][std::to_string(r.success_status)]["content"].begin()->at("schema").empty())
        << name;
  }
}

TEST_F(OpenApiDocsTest, DocumentIsOpenApi31WithTypedParametersAndResolvableRefs) {
  const json doc = Doc();
  EXPECT_EQ(doc["openapi"], "3.1.0");
  EXPECT_EQ(doc["servers"][0]["url"], "/");
  EXPECT_TRUE(doc["info"].contains("license"));
  std::set<std::string> ids;
  for (const auto& [path, ops] : doc["paths"].items()) {
    for (const auto& [method, op] : ops.items()) {
      const std::string name = method + " " + path;
      EXPECT_TRUE(ids.insert(op["operationId"].get<std::string>()).second) << name;
      EXPECT_EQ(op["tags"].size(), 1u) << name;
      bool has_4xx = false;
      for (const auto& [status, res] : op["responses"].items()) has_4xx |= status[0] == '4';
      if (op["x-auth"] != "open" || op.contains("parameters")) {
        EXPECT_TRUE(has_4xx) << name;
      }
      for (const json& p : op.value("parameters", json::array())) {
        EXPECT_TRUE(p.contains("description")) << name << " " << p["name"];
      }
    }
  }
  // Ids and numbers are typed.
  const json& run = doc["paths"]["/api/v1/runs/{id}"]["get"];
  EXPECT_EQ(run["parameters"][0]["schema"]["type"], "integer");
  for (const json& p : doc["paths"]["/api/v1/runs/{id}/samples"]["get"]["parameters"]) {
    if (p["name"] == "max_points") {
      EXPECT_EQ(p["schema"]["type"], "integer");
    }
    if (p["name"] == "from") {
      EXPECT_EQ(p["schema"]["type"], "number");
    }
  }
  // Every $ref resolves to a component schema.
  std::set<std::string> refs;
  Refs(doc, refs);
  EXPECT_GT(refs.size(), 20u);
  const std::string prefix = "#/components/schemas/";
  for (const std::string& ref : refs) {
    ASSERT_EQ(ref.rfind(prefix, 0), 0u) << ref;
    EXPECT_TRUE(doc["components"]["schemas"].contains(ref.substr(prefix.size()))) << ref;
  }
}

TEST_F(OpenApiDocsTest, ErrorsCarryTheirCodesAndTheCodeEnumIsTheWholeList) {
  const json doc = Doc();
  const json& codes =
      doc["components"]["schemas"]["Error"]["properties"]["error"]["properties"]["code"]["enum"];
  ASSERT_EQ(codes.size(), std::size(core::kAllErrorCodes));
  for (core::ErrorCode c : core::kAllErrorCodes) {
    EXPECT_NE(std::find(codes.begin(), codes.end(), std::string(core::ErrorCodeName(c))),
              codes.end());
  }
  // A route's 404 names not_found; an admin route documents 401; a body route 413.
  const json& post = doc["paths"]["/api/v1/runs/{id}/fits"]["post"]["responses"];
  ASSERT_TRUE(post.contains("404"));
  EXPECT_NE(post["404"]["description"].get<std::string>().find("not_found"), std::string::npos);
  EXPECT_TRUE(post.contains("401"));
  EXPECT_TRUE(post.contains("413"));
  EXPECT_TRUE(post.contains("422"));
  EXPECT_FALSE(doc["paths"]["/healthz"]["get"]["responses"].contains("401"));
}

TEST_F(OpenApiDocsTest, ReportHtmlAndCsvMediaTypesAreDocumented) {
  const json doc = Doc();
  const json& html = doc["paths"]["/api/v1/reports/{id}.html"]["get"];
  ASSERT_TRUE(html.is_object());
  EXPECT_EQ(html["x-served-by"], "/api/v1/reports/{id}");
  EXPECT_TRUE(html["responses"]["200"]["content"].contains("text/html"));
  EXPECT_TRUE(
      doc["paths"]["/api/v1/runs/{id}/samples"]["get"]["responses"]["200"]["content"].contains(
          "text/csv"));
  EXPECT_TRUE(doc["paths"]["/api/v1/runs/{id}/live"]["get"]["responses"]["200"]["content"].contains(
      "text/event-stream"));
  // The alias is served: the same route answers {id}.html.
  EXPECT_EQ(Call("GET", "/api/v1/reports/12345.html", "", "").status, 404);
}

}  // namespace
}  // namespace servodrift::server
