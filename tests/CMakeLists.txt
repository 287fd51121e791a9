find_package(GTest REQUIRED)
include(GoogleTest)

# One test binary per test file (tests/<module>/<name>_test.cc mirrors
# <module>/src/<name>.cc), so a test links only the library it exercises.
function(servodrift_add_tests module library)
  file(GLOB sources CONFIGURE_DEPENDS ${module}/*_test.cc)
  foreach(source IN LISTS sources)
    get_filename_component(name ${source} NAME_WE)
    set(target ${module}_${name})
    add_executable(${target} ${source})
    target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(${target} PRIVATE ${library} GTest::gtest_main GTest::gmock)
    target_compile_definitions(${target} PRIVATE SERVODRIFT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    if(module STREQUAL "server")
      # Server tests may run the real binary.
      target_compile_definitions(${target} PRIVATE SERVODRIFT_BINARY="$<TARGET_FILE:servodrift>")
      add_dependencies(${target} servodrift)
    endif()
    gtest_discover_tests(${target} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endforeach()
endfunction()

servodrift_add_tests(core servodrift_core)
servodrift_add_tests(server servodrift_server)

if(SERVODRIFT_BUILD_BENCH)
  add_subdirectory(bench)
endif()
