# reports: how a fit is written (the fit JSON contract, the Table-1 text),
# min/max decimation, the acceptance report (builder, SVG, HTML), reports
# from the stored fits, the nightly reporter, the lab's time zone of printed
# times (date/tz.h). Reads the store; no network.
servodrift_room(reports fit_format.cc decimate.cc stored_fit.cc report_builder.cc report_from_store.cc
                json_schemas.cc
                nightly.cc model_spc.cc history_values.cc aging_limits.cc time_zone.cc)
target_link_libraries(servodrift_reports
  PUBLIC servodrift_core servodrift_storage nlohmann_json::nlohmann_json
  PRIVATE servodrift_wire servodrift_version OpenSSL::Crypto spdlog::spdlog Threads::Threads
          date::date-tz)
