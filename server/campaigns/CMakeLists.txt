# campaigns: the window fit and the fit of a stored window (the use case shared
# by the API and the scheduler), the campaign schedule of a run (pure), the
# scheduler thread. The window fit writes its
# result in the reports room's fit JSON, so campaigns → reports.
servodrift_room(campaigns window_fit.cc stored_window_fit.cc campaign_schedule.cc scheduler.cc warmup_auto.cc
                early_verdicts.cc
                angle_unit.cc)
target_link_libraries(servodrift_campaigns
  PUBLIC servodrift_core servodrift_storage nlohmann_json::nlohmann_json
  PRIVATE servodrift_wire servodrift_reports servodrift_metrics spdlog::spdlog Threads::Threads)
