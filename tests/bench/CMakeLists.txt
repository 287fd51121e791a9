find_package(benchmark REQUIRED)
file(GLOB SERVODRIFT_BENCH_SOURCES CONFIGURE_DEPENDS *_bench.cc)
add_executable(servodrift_bench ${SERVODRIFT_BENCH_SOURCES})
target_link_libraries(servodrift_bench PRIVATE servodrift_server benchmark::benchmark_main)
