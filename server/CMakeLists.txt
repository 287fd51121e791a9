# The rooms of the service: one static library per folder, each with its
# public headers in <room>/include/<room>/ (included as "<room>/name.h") and
# its sources beside its CMakeLists.txt. A room's include folder is PUBLIC
# only for its own library, and every link below is PRIVATE unless the room's
# public headers include the other room's, so a header of a room a target does
# not link is not found: a wrong arrow is a compile (or link) error. The
# allowed arrows are the table in tests/check_arrows.py, explained in
# server/ARCHITECTURE.md; tests/run.sh checks them.

# servodrift_room(NAME SOURCE...): the library servodrift_NAME of server/NAME/.
function(servodrift_room name)
  add_library(servodrift_${name} STATIC ${ARGN})
  target_include_directories(servodrift_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
endfunction()

# The program version, for the rooms that print or record it.
add_library(servodrift_version INTERFACE)
target_compile_definitions(servodrift_version INTERFACE SERVODRIFT_VERSION="${PROJECT_VERSION}")

add_subdirectory(wire)       # sample, CSV, NDJSON and the TCP line protocol, JSON helpers
add_subdirectory(metrics)    # the Prometheus registry
add_subdirectory(tls)        # OpenSSL contexts and the maybe-TLS stream
add_subdirectory(storage)    # SQLite: connection, migrations, store, the writer, backup; all SQL
add_subdirectory(reports)    # fit JSON/table, decimation, report builder, HTML/SVG, nightly
add_subdirectory(campaigns)  # window fit, campaign schedule, scheduler
add_subdirectory(net)        # listen addresses, router and auth, HTTP server, static files
add_subdirectory(ingest)     # the TCP ingest listener
add_subdirectory(api)        # the JSON HTTP API
add_subdirectory(client)     # `feed`: the TCP ingest client
add_subdirectory(app)        # CLI subcommands, settings, `serve`
