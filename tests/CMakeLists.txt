find_package(GTest REQUIRED)
include(GoogleTest)

# One test binary per test file. tests/ mirrors the source tree:
# tests/core/<name>_test.cc tests core/src/<name>.cc, and
# tests/server/<room>/<name>_test.cc tests server/<room>/<name>.cc. A test
# links only the room libraries whose headers it includes: its room's
# (servodrift_add_tests) and, for a test that also drives other rooms, those
# named by servodrift_test_links.

# servodrift_add_tests(DIR [LIBRARY...]): a binary DIR_NAME (slashes as
# underscores) for each DIR/NAME_test.cc, linked with LIBRARY....
function(servodrift_add_tests dir)
  file(GLOB sources CONFIGURE_DEPENDS ${dir}/*_test.cc)
  string(REPLACE "/" "_" prefix "${dir}")
  foreach(source IN LISTS sources)
    get_filename_component(name ${source} NAME_WE)
    set(target ${prefix}_${name})
    add_executable(${target} ${source})
    target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(${target} PRIVATE ${ARGN} GTest::gtest_main GTest::gmock)
    target_compile_definitions(${target} PRIVATE SERVODRIFT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    if(dir MATCHES "^server/")
      # Server tests may run the real binary.
      target_link_libraries(${target} PRIVATE nlohmann_json::nlohmann_json)
      target_compile_definitions(${target} PRIVATE SERVODRIFT_BINARY="$<TARGET_FILE:servodrift>")
      add_dependencies(${target} servodrift)
    endif()
    gtest_discover_tests(${target} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endforeach()
endfunction()

# servodrift_test_links(TARGET LIBRARY...): more libraries for one test.
function(servodrift_test_links target)
  target_link_libraries(${target} PRIVATE ${ARGN})
endfunction()

servodrift_add_tests(core servodrift_core)

servodrift_add_tests(server/wire servodrift_wire)
servodrift_add_tests(server/storage servodrift_storage)
servodrift_add_tests(server/reports servodrift_reports)
servodrift_add_tests(server/campaigns servodrift_campaigns)
servodrift_add_tests(server/net servodrift_net)
servodrift_add_tests(server/ingest servodrift_ingest)
servodrift_add_tests(server/api servodrift_api)
servodrift_add_tests(server/client servodrift_client)
servodrift_add_tests(server/tls servodrift_tls)
# cli, service and campaign_service run only the binary.
servodrift_add_tests(server/app)

# Tests that include the headers of more rooms than their own.
servodrift_test_links(server_reports_fit_format_test servodrift_version)
servodrift_test_links(server_reports_report_from_store_test servodrift_api servodrift_campaigns
                      servodrift_metrics servodrift_version OpenSSL::Crypto)
servodrift_test_links(server_reports_nightly_test servodrift_storage)
servodrift_test_links(server_campaigns_scheduler_test servodrift_api servodrift_storage
                      servodrift_metrics)
servodrift_test_links(server_campaigns_scheduler_lifecycle_test servodrift_storage
                      servodrift_metrics)
servodrift_test_links(server_campaigns_window_fit_test servodrift_reports)
servodrift_test_links(server_net_http_server_test servodrift_metrics)
servodrift_test_links(server_net_router_test servodrift_metrics)
servodrift_test_links(server_net_http_admission_test servodrift_metrics)
servodrift_test_links(server_net_listener_test servodrift_metrics Boost::headers Threads::Threads)
servodrift_test_links(server_ingest_ingest_server_test servodrift_wire servodrift_storage
                      servodrift_metrics servodrift_net)
servodrift_test_links(server_api_api_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_lifecycle_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_run_stream_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_metrics_promtool_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_gyro_history_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_compare_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_audit_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_model_spc_test servodrift_storage servodrift_metrics
                      servodrift_reports)
servodrift_test_links(server_api_web_test servodrift_net servodrift_storage servodrift_metrics)
servodrift_test_links(server_api_openapi_docs_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_tls_tls_test servodrift_client servodrift_wire servodrift_net
                      servodrift_ingest servodrift_storage servodrift_metrics OpenSSL::Crypto)
servodrift_test_links(server_app_config_test servodrift_app)
servodrift_test_links(server_app_cli_test servodrift_version)
servodrift_test_links(server_app_users_cli_test servodrift_storage)
# Storage failures through every room that writes (tests/support/fault_vfs.h
# is an SQLite VFS, hence SQLite itself).
servodrift_test_links(server_app_storage_failure_test servodrift_api servodrift_client
                      servodrift_ingest servodrift_storage servodrift_wire servodrift_metrics
                      SQLite::SQLite3)
servodrift_test_links(server_app_storage_failure_service_test servodrift_storage
                      servodrift_wire)
# Holes filled end to end: a stored run, the TCP listener and the feed.
servodrift_test_links(server_app_feed_fill_test servodrift_client servodrift_ingest
                      servodrift_storage servodrift_wire servodrift_metrics)
# Table adapters end to end: a pty / UDP source, the TCP listener, a stored run.
servodrift_test_links(server_app_table_adapter_test servodrift_client servodrift_ingest
                      servodrift_storage servodrift_wire servodrift_metrics)

# `feed --serial` through a socat pty pair against the real service
# (unplugged and plugged back); skipped (77) without socat.
add_test(NAME feed_serial_socat COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/server/client/feed_serial_socat.sh)
set_tests_properties(feed_serial_socat PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120
                     ENVIRONMENT "SERVODRIFT_BIN=$<TARGET_FILE:servodrift>")

# Checks of the source tree itself (Python 3 standard library): no SQL outside
# server/storage/, and the arrow check's own self-test (the arrow check of the
# build, which configures a scratch tree, is a step of tests/run.sh).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME sql_only_in_storage
         COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/check_sql_in_storage.py
                 --source-dir ${PROJECT_SOURCE_DIR})
add_test(NAME arrows_self_test
         COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/check_arrows.py --self-test)

if(SERVODRIFT_BUILD_BENCH)
  add_subdirectory(bench)
endif()
servodrift_test_links(server_api_friction_test servodrift_storage servodrift_metrics)
servodrift_test_links(server_ingest_check_hello_test servodrift_storage servodrift_wire)
