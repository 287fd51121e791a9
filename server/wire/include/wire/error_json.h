// The JSON of an error: one builder for every error body the service and the
// CLI write (HTTP answers, `fit --format json`, stored fit and job results),
// so the shape {"error": {"code", "message"}} is written in one place
// (server/ARCHITECTURE.md, "Errors"). The code is its wire string
// (core/error_code.h ErrorCodeName).
#pragma once

#include <nlohmann/json.hpp>

#include "core/result.h"

namespace servodrift::server {

// {"code": "<wire string>", "message": "..."}: the inner object.
nlohmann::json ErrorObject(const core::Error& e);

// {"error": {"code": "<wire string>", "message": "..."}}: an error body.
nlohmann::json ErrorBody(const core::Error& e);

}  // namespace servodrift::server
