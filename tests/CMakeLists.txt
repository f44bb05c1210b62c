include(GoogleTest)
configure_file(test_data.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/fovea_test_data.hpp @ONLY)
add_library(fovea_test_support INTERFACE)
target_include_directories(fovea_test_support INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/generated ${CMAKE_CURRENT_SOURCE_DIR})

function(fovea_add_test name)
  add_executable(${name} ${ARGN})
  fovea_target_options(${name})
  target_link_libraries(${name} PRIVATE fovea_test_support GTest::gtest_main GTest::gtest)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "FOVEA_BIN_DIR=${CMAKE_BINARY_DIR}/bin")
endfunction()

fovea_add_test(common_tests
  common/foveation_test.cpp
  common/profile_io_test.cpp
  common/partition_test.cpp
  common/sampling_test.cpp
  common/metrics_test.cpp
  common/frames_test.cpp
  common/codec_test.cpp
  common/codec_fovea_test.cpp
  common/codec_entropy_test.cpp
)
target_link_libraries(common_tests PRIVATE fovea_common ZLIB::ZLIB ${PCL_LIBRARIES})
target_include_directories(common_tests PRIVATE ${CMAKE_SOURCE_DIR}/common/src)  # codec internals
target_include_directories(common_tests SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})

fovea_add_test(server_tests
  remote_server/gaze/raycaster_test.cpp
  remote_server/oneshot_test.cpp
)
target_link_libraries(server_tests PRIVATE fovea_server_core nlohmann_json::nlohmann_json)

fovea_add_test(client_tests
  operator_client/offline_decode_test.cpp
)
target_link_libraries(client_tests PRIVATE fovea_client_core fovea_server_core nlohmann_json::nlohmann_json)

# The command-line contract, exit codes included, exercised on the real binaries.
add_test(NAME cli_oneshot COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/oneshot_cli_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})

if(FOVEA_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(bench_foveation bench/foveation_bench.cpp)
  fovea_target_options(bench_foveation)
  target_link_libraries(bench_foveation PRIVATE fovea_common fovea_test_support benchmark::benchmark)
  add_executable(bench_codec bench/codec_bench.cpp)
  fovea_target_options(bench_codec)
  target_link_libraries(bench_codec PRIVATE fovea_common fovea_test_support nlohmann_json::nlohmann_json)
endif()
