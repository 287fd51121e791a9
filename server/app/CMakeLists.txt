# app: the command line (simulate, fit, compare, feed, backup, serve), the
# service's settings, and `serve`, which builds the rooms and owns their start
# and stop order. Nothing links app but the executable.
servodrift_room(app cli.cc config.cc serve.cc users_cli.cc)
target_link_libraries(servodrift_app
  PUBLIC servodrift_core servodrift_net
  PRIVATE servodrift_wire servodrift_metrics servodrift_tls servodrift_storage
          servodrift_reports servodrift_campaigns servodrift_ingest servodrift_api
          servodrift_client servodrift_version CLI11::CLI11 Boost::headers spdlog::spdlog
          nlohmann_json::nlohmann_json Threads::Threads)
