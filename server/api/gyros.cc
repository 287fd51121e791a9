// HTTP API, gyros: a gyro's runs and fits, and its history route (the statistics:
// api/gyro_history.h).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/post.hpp>
#include <charconv>
#include <chrono>
#include <cmath>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "api/gyro_history.h"
#include "api_impl.h"
#include "wire/json_util.h"

namespace servodrift::server {

void Api::Impl::GetGyro(Request&, const PathParams& p, Reply reply) {
  const std::string serial = p.at("serial");
  auto out = readers.With([&](StoreReader& r) -> core::Result<json> {
    auto gyro = r.GetGyro(serial);
    if (!gyro) return gyro.error();
    json runs = json::array();
    RunFilter f;
    f.gyro_serial = serial;
    f.limit = 1000;
    constexpr int kMaxPages = 10;
    for (int page = 0; page < kMaxPages; ++page) {
      auto pg = r.ListRuns(f);
      if (!pg) return pg.error();
      for (const RunInfo& run : pg->runs) {
        auto fits = r.ListFits(run.id);
        if (!fits) return fits.error();
        json fj = json::array();
        for (const FitRecord& fr : *fits) fj.push_back(FitSummary(fr));
        auto with_schedule = RunWithSchedule(r, run);
        if (!with_schedule) return with_schedule.error();
        json rj = std::move(with_schedule).value();
        rj["fits"] = std::move(fj);
        runs.push_back(std::move(rj));
      }
      if (!pg->next_cursor) break;
      f.cursor = pg->next_cursor;
    }
    return json{{"serial", gyro->serial}, {"model", gyro->model}, {"runs", runs}};
  });
  if (!out) return reply(Response::FromError(out.error()));
  reply(Response::Json(200, *out));
}

// The history statistics (api/gyro_history.h, core/METHOD.md §8).
void Api::Impl::GetGyroHistory(Request& req, const PathParams& p, Reply reply) {
  auto query = ParseGyroHistoryQuery(req.query);
  if (!query) return reply(Response::FromError(query.error()));
  auto out = readers.With(
      [&](StoreReader& r) { return GyroHistoryJson(r, p.at("serial"), query.value()); });
  if (!out) return reply(Response::FromError(out.error()));
  reply(Response::Json(200, *out));
}

}  // namespace servodrift::server
