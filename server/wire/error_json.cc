// Error JSON (see wire/error_json.h).
#include "wire/error_json.h"

#include <string>

namespace servodrift::server {

nlohmann::json ErrorObject(const core::Error& e) {
  return {{"code", std::string(e.name())}, {"message", e.message}};
}

nlohmann::json ErrorBody(const core::Error& e) { return {{"error", ErrorObject(e)}}; }

}  // namespace servodrift::server
