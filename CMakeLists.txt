cmake_minimum_required(VERSION 3.25)
project(servodrift VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SERVODRIFT_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SERVODRIFT_BUILD_BENCH "Build the Google Benchmark suite" ON)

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

# --- core: pure numerics on Eigen, no I/O -----------------------------------
file(GLOB SERVODRIFT_CORE_SOURCES CONFIGURE_DEPENDS core/src/*.cc)
add_library(servodrift_core STATIC ${SERVODRIFT_CORE_SOURCES})
target_include_directories(servodrift_core PUBLIC core/include PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(servodrift_core PUBLIC Eigen3::Eigen)

# --- server: CLI, I/O, (later) networking and storage; depends on core ------
file(GLOB SERVODRIFT_SERVER_SOURCES CONFIGURE_DEPENDS server/src/*.cc)
add_library(servodrift_server STATIC ${SERVODRIFT_SERVER_SOURCES})
target_include_directories(servodrift_server PUBLIC server/include)
target_link_libraries(servodrift_server
  PUBLIC servodrift_core nlohmann_json::nlohmann_json CLI11::CLI11
         spdlog::spdlog Threads::Threads SQLite::SQLite3 Boost::headers
         OpenSSL::SSL OpenSSL::Crypto)
target_compile_definitions(servodrift_server
  PUBLIC SERVODRIFT_VERSION="${PROJECT_VERSION}")

# The executable is the library plus a thin main.
add_executable(servodrift server/main.cc)
target_link_libraries(servodrift PRIVATE servodrift_server)

if(SERVODRIFT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
