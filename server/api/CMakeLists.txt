# api: the JSON HTTP API, a RequestHandler on the router (no socket): runs,
# samples, live stream, fits, reports, tables, profiles, gyro history.
servodrift_room(api api.cc tables.cc runs.cc samples.cc live.cc fits.cc profiles.cc gyros.cc
                reports.cc gyro_history.cc idempotency.cc
                openapi_docs.cc lifecycle.cc
                run_metrics.cc keys.cc audit.cc models.cc compare.cc)
target_link_libraries(servodrift_api
  PUBLIC servodrift_core servodrift_net
  PRIVATE servodrift_wire servodrift_storage servodrift_reports servodrift_campaigns
          servodrift_metrics servodrift_version Boost::headers nlohmann_json::nlohmann_json
          spdlog::spdlog Threads::Threads)
