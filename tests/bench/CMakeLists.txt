find_package(benchmark REQUIRED)
file(GLOB SERVODRIFT_BENCH_SOURCES CONFIGURE_DEPENDS *_bench.cc)
add_executable(servodrift_bench ${SERVODRIFT_BENCH_SOURCES})
# api and reports for history_bench.cc (the gyro history on a stored fleet).
target_link_libraries(servodrift_bench PRIVATE servodrift_wire servodrift_storage
                                               servodrift_reports servodrift_api
                                               benchmark::benchmark_main)
target_include_directories(servodrift_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)

# The TCP ingest load generator (not a Google Benchmark: tests/bench/http_bench.sh
# runs it against a live `servodrift serve`). Not named *_bench.cc, so the glob
# above leaves it out.
add_executable(servodrift_ingest_load ingest_load.cc)
target_link_libraries(servodrift_ingest_load PRIVATE servodrift_wire servodrift_net CLI11::CLI11
                                                      Boost::headers nlohmann_json::nlohmann_json)

# The early-verdict figures on held-out simulated campaigns (a table, not a
# timing; core/METHOD.md §10). Not named *_bench.cc, so the glob above leaves it out.
add_executable(servodrift_early_verdict_figures early_verdict_figures.cc)
target_link_libraries(servodrift_early_verdict_figures PRIVATE servodrift_core)
target_include_directories(servodrift_early_verdict_figures PRIVATE ${PROJECT_SOURCE_DIR}/tests)

# The coverage of the random-effects mean's interval and its variants
# (core/METHOD.md §8.3; a table, not a timing). Not named *_bench.cc.
add_executable(servodrift_history_mean_coverage history_mean_coverage.cc)
target_link_libraries(servodrift_history_mean_coverage PRIVATE servodrift_core)
target_include_directories(servodrift_history_mean_coverage PRIVATE ${PROJECT_SOURCE_DIR}/core/src)
