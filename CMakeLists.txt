cmake_minimum_required(VERSION 3.25)
project(servodrift VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SERVODRIFT_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SERVODRIFT_BUILD_BENCH "Build the Google Benchmark suite" ON)
option(SERVODRIFT_FUZZ "Build the libFuzzer targets in tests/fuzz (needs Clang)" OFF)

# Every dependency comes from the system (Debian 12 packages); nothing is
# downloaded at configure time.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(CLI11 2.1 REQUIRED)
find_package(spdlog 1.10 REQUIRED)
find_package(Threads REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(Boost 1.74 REQUIRED)  # header-only: Asio, Beast
find_package(OpenSSL 3 REQUIRED)   # SHA-256 for tokens, TLS
# Howard Hinnant's date/tz.h on the OS tzdb (/usr/share/zoneinfo):
# libhowardhinnant-date-dev, target date::date-tz (reports' time zone).
find_package(date 3 REQUIRED CONFIG)

# --- core: pure numerics on Eigen, no I/O -----------------------------------
file(GLOB SERVODRIFT_CORE_SOURCES CONFIGURE_DEPENDS core/src/*.cc)
add_library(servodrift_core STATIC ${SERVODRIFT_CORE_SOURCES})
target_include_directories(servodrift_core PUBLIC core/include PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(servodrift_core PUBLIC Eigen3::Eigen)

# --- server: the rooms of the service, one library each (server/ARCHITECTURE.md)
add_subdirectory(server)

# The executable is the application library plus a thin main (at the top, so
# it stays build/<preset>/servodrift).
add_executable(servodrift server/main.cc)
target_link_libraries(servodrift PRIVATE servodrift_app)

if(SERVODRIFT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(SERVODRIFT_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "SERVODRIFT_FUZZ needs Clang for libFuzzer "
                        "(compiler: ${CMAKE_CXX_COMPILER_ID}); use `cmake --preset fuzz`")
  endif()
  add_subdirectory(tests/fuzz)
endif()
