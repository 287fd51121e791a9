# libFuzzer targets for the CSV, NDJSON and TCP line parsers,
# built only with -DSERVODRIFT_FUZZ=ON and Clang (the `fuzz` preset); run by
# tests/run.sh for a fixed time each, e.g.
#   build/fuzz/tests/fuzz/fuzz_csv -max_total_time=60 CORPUS_DIR
#
# The parsers are compiled here from the sources of the wire room (csv.cc and
# ingest_protocol.cc need only the standard library, nlohmann/json and core's
# headers) rather than by linking servodrift_wire, so that they are built
# with the fuzzer's instrumentation. Both the parsers and the targets
# are instrumented for coverage and checked by ASan and UBSan; any UBSan
# report aborts, so libFuzzer keeps the input.
set(SERVODRIFT_FUZZ_SANITIZE address,undefined)
set(SERVODRIFT_FUZZ_FLAGS -fno-sanitize-recover=all -fno-omit-frame-pointer)

add_library(servodrift_fuzz_parsers OBJECT
  ${PROJECT_SOURCE_DIR}/server/wire/csv.cc
  ${PROJECT_SOURCE_DIR}/server/wire/ingest_protocol.cc)
target_include_directories(servodrift_fuzz_parsers
  PUBLIC ${PROJECT_SOURCE_DIR}/server/wire/include ${PROJECT_SOURCE_DIR}/core/include)
target_link_libraries(servodrift_fuzz_parsers PUBLIC nlohmann_json::nlohmann_json)
target_compile_options(servodrift_fuzz_parsers PRIVATE
  -fsanitize=fuzzer-no-link,${SERVODRIFT_FUZZ_SANITIZE} ${SERVODRIFT_FUZZ_FLAGS})

foreach(target IN ITEMS fuzz_csv fuzz_ndjson fuzz_ingest_line)
  add_executable(${target} ${target}.cc)
  target_link_libraries(${target} PRIVATE servodrift_fuzz_parsers)
  target_compile_options(${target} PRIVATE
    -fsanitize=fuzzer,${SERVODRIFT_FUZZ_SANITIZE} ${SERVODRIFT_FUZZ_FLAGS})
  target_link_options(${target} PRIVATE -fsanitize=fuzzer,${SERVODRIFT_FUZZ_SANITIZE})
endforeach()
