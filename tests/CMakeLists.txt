include(GoogleTest)
configure_file(test_data.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/fovea_test_data.hpp @ONLY)
add_library(fovea_test_support INTERFACE)
target_include_directories(fovea_test_support INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/generated ${CMAKE_CURRENT_SOURCE_DIR})

function(fovea_add_test name)
  cmake_parse_arguments(ARG "" "RESOURCE_LOCK" "" ${ARGN})
  add_executable(${name} ${ARG_UNPARSED_ARGUMENTS})
  fovea_target_options(${name})
  target_link_libraries(${name} PRIVATE fovea_test_support GTest::gtest_main GTest::gtest)
  set(props ENVIRONMENT "FOVEA_BIN_DIR=${CMAKE_BINARY_DIR}/bin")
  if(ARG_RESOURCE_LOCK)
    list(APPEND props RESOURCE_LOCK ${ARG_RESOURCE_LOCK})
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ${props})
endfunction()

fovea_add_test(common_tests
  common/foveation_test.cpp
  common/profile_io_test.cpp
  common/partition_test.cpp
  common/sampling_test.cpp
  common/metrics_test.cpp
  common/frames_test.cpp
  common/codec_test.cpp
  common/codec_parts_test.cpp
  common/protocol/messages_test.cpp
  common/protocol/dispersion_test.cpp
  common/protocol/probe_train_test.cpp
  common/protocol/validate_test.cpp
  common/protocol/clock_offset_test.cpp
  common/protocol/send_queue_test.cpp
  common/cloud_io_test.cpp
  common/acuity_error_test.cpp
  common/robot/panda_test.cpp
  common/robot/dls_test.cpp
  common/codec_fovea_test.cpp
  common/codec_entropy_test.cpp
  common/codec/radix_sort_test.cpp
  common/codec/octree_kernels_test.cpp
  common/bytes_test.cpp
  common/parallel_test.cpp
  common/lod_map_test.cpp
  common/exact_path_test.cpp
)
target_link_libraries(common_tests PRIVATE fovea_common ZLIB::ZLIB ${PCL_LIBRARIES})
target_include_directories(common_tests PRIVATE ${CMAKE_SOURCE_DIR}/common/src)  # codec internals
target_include_directories(common_tests SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})

fovea_add_test(codec_golden_tests common/codec_fovea_golden_test.cpp)
target_link_libraries(codec_golden_tests PRIVATE fovea_common)

fovea_add_test(server_tests
  remote_server/gaze/raycaster_test.cpp
  remote_server/gaze/live_raycaster_test.cpp
  remote_server/oneshot_test.cpp
  remote_server/frame_pipeline_test.cpp
  remote_server/part_cache_test.cpp
  remote_server/config_test.cpp
  remote_server/robot/simulated_panda_test.cpp
  remote_server/robot/arbiter_test.cpp
)
target_link_libraries(server_tests PRIVATE fovea_server_core nlohmann_json::nlohmann_json spdlog::spdlog)

fovea_add_test(rate_tests
  remote_server/rate/quality_test.cpp
  remote_server/rate/path_estimate_test.cpp
  remote_server/rate/controller_test.cpp
  remote_server/rate/reuse_test.cpp
  remote_server/rate/reuse_lod_test.cpp
  remote_server/rate/operator_rate_test.cpp
)
target_link_libraries(rate_tests PRIVATE fovea_server_core)

fovea_add_test(capture_tests
  remote_server/capture/frame_test.cpp
  remote_server/capture/source_config_test.cpp
  remote_server/capture/synthetic_test.cpp
  remote_server/capture/frames_source_test.cpp
  remote_server/capture/tum_test.cpp
  remote_server/capture/klg_test.cpp
  remote_server/capture/openni2_test.cpp
)
target_link_libraries(capture_tests PRIVATE fovea_server_core)

fovea_add_test(fusion_tests
  remote_server/fusion/surfel_map_test.cpp
  remote_server/fusion/fusion_map_source_test.cpp
  remote_server/fusion/live_lod_test.cpp
  remote_server/fusion/tracker_test.cpp
)
target_link_libraries(fusion_tests PRIVATE fovea_server_core fovea_client_core yaml-cpp spdlog::spdlog nlohmann_json::nlohmann_json)

fovea_add_test(client_tests
  operator_client/offline_decode_test.cpp
  operator_client/sync_buffer_test.cpp
  operator_client/gaze/gaze_source_test.cpp
  operator_client/config_test.cpp
  operator_client/teleop/controller_test.cpp
  operator_client/teleop/udp_controller_test.cpp
  operator_client/teleop/teleoperator_test.cpp
  operator_client/teleop/pick_and_place_test.cpp
)
target_link_libraries(client_tests PRIVATE fovea_client_core fovea_server_core nlohmann_json::nlohmann_json Boost::headers Threads::Threads)

# TLS 1.3 with mutual authentication: real OpenSSL, certificates from scripts/make_certs.sh, openssl
# s_client, loopback sockets (ports 22100-22139).
fovea_add_test(tls_tests common/net/tls_test.cpp)
target_link_libraries(tls_tests PRIVATE fovea_tls)

# Both daemons over real sockets on loopback.
# One loopback streaming test at a time: two servers and their clients at once on two cores measure
# the machine, not the code.
fovea_add_test(streaming_tests RESOURCE_LOCK loopback_streaming remote_server/net/streaming_test.cpp
  remote_server/net/pipeline_identity_test.cpp remote_server/net/part_cache_streaming_test.cpp)
target_link_libraries(streaming_tests PRIVATE fovea_server_core fovea_client_core Boost::boost spdlog::spdlog nlohmann_json::nlohmann_json)
# The server against a hostile peer (issue 13); ports 26000-26199.
fovea_add_test(hardening_tests RESOURCE_LOCK loopback_streaming remote_server/net/hardening_test.cpp)
target_link_libraries(hardening_tests PRIVATE fovea_server_core fovea_client_core Boost::boost spdlog::spdlog OpenSSL::Crypto)
fovea_add_test(rate_streaming_tests RESOURCE_LOCK loopback_streaming remote_server/net/rate_streaming_test.cpp
  remote_server/net/operator_pipeline_test.cpp)
target_link_libraries(rate_streaming_tests PRIVATE fovea_server_core fovea_client_core Boost::boost spdlog::spdlog OpenSSL::Crypto nlohmann_json::nlohmann_json)

# Both daemons over TLS: a recording relay, a flipped byte, a restart, robot command replay and
# injection (ports 22300-22399).
fovea_add_test(tls_streaming_tests RESOURCE_LOCK loopback_streaming remote_server/net/tls_streaming_test.cpp)
target_link_libraries(tls_streaming_tests PRIVATE fovea_server_core fovea_client_core fovea_tls Boost::boost spdlog::spdlog)
# The real daemons with openssl s_client: handshakes on the control and a region port, refusals
# logged with their reasons, a TLS stream, key file checks (ports 22200-22299).
add_test(NAME cli_tls COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/tls_daemon_test.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(cli_tls PROPERTIES TIMEOUT 180 RESOURCE_LOCK loopback_streaming)

# Rendering handoff (shared memory, textures, exports) and the viewer's pure parts.
fovea_add_test(handoff_tests
  operator_client/handoff/texture_conversion_test.cpp
  operator_client/handoff/shm_handoff_test.cpp
  operator_client/handoff/c_header_check.c
  operator_client/handoff/c_header_test.cpp
  operator_client/handoff/frame_export_test.cpp
  operator_client/handoff/handoff_config_test.cpp
  operator_client/viewer/camera_test.cpp
)
target_link_libraries(handoff_tests PRIVATE fovea_client_core Threads::Threads)

# The viewer's OpenGL side: offscreen snapshots of a real frame (EGL + Mesa), and the window
# under Xvfb streaming from a real server (skips without Xvfb).
if(FOVEA_WITH_VIEWER)
  fovea_add_test(viewer_tests operator_client/viewer/snapshot_test.cpp)
  target_link_libraries(viewer_tests PRIVATE fovea_client_viewer PNG::PNG)
  add_test(NAME viewer_xvfb COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/operator_client/viewer/viewer_xvfb_test.sh
           ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
  set_tests_properties(viewer_xvfb PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
endif()

# The handoff written by the real client (streaming from a real server on loopback), read back by
# the example reader and by a Python script, checked against the client's own PLY dumps.
add_test(NAME handoff_e2e COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/operator_client/handoff/handoff_e2e_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
set_tests_properties(handoff_e2e PROPERTIES TIMEOUT 120)

# The Foxglove bridge: its encoding (no network) and the bridge itself over loopback (ports 24000-24099).
fovea_add_test(bridge_tests
  operator_client/bridge/foxglove_messages_test.cpp
  operator_client/bridge/foxglove_bridge_test.cpp
)
target_link_libraries(bridge_tests PRIVATE fovea_client_bridge nlohmann_json::nlohmann_json Boost::boost spdlog::spdlog
                      Threads::Threads)

# The bridge and the web view seen by clients we did not write (Node's FoxgloveClient, headless
# chromium), on the real daemons (ports 24200-24299, the live fused room 24330-24351); the web view's
# screenshots go to the build tree.
foreach(mode client browser stalled live)
  add_test(NAME foxglove_${mode} COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/web/web_e2e_test.sh ${mode}
           ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR} ${CMAKE_BINARY_DIR}/web_view)
  set_tests_properties(foxglove_${mode} PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77 RESOURCE_LOCK loopback_streaming)
endforeach()

# The command-line contract, exit codes included, exercised on the real binaries.
add_test(NAME cli_oneshot COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/oneshot_cli_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})

# One config path: --set in every section, the profiles found without --config (ports 23100, 23210-23239).
add_test(NAME cli_config COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/config_cli_test.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(cli_config PROPERTIES TIMEOUT 120)

# Issue 13's command-line and signal cases on the real binaries.
add_test(NAME cli_hardening COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/hardening_cli_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
set_tests_properties(cli_hardening PROPERTIES TIMEOUT 120 RESOURCE_LOCK loopback_streaming)

# operator_client's sources and outputs: a bad one exits 2 before streaming (issue 15); port 23500.
add_test(NAME cli_client_inputs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/client_inputs_cli_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
set_tests_properties(cli_client_inputs PROPERTIES TIMEOUT 120 RESOURCE_LOCK loopback_streaming)

# The paper's Teleop trial over real sockets (about 110 s).
add_test(NAME pick_and_place COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/pick_and_place_test.sh
         ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
# Alone (RUN_SERIAL): each target is scored at its trace time, so a neighbour test that takes a core
# while the arm closes in on a target can leave it a fraction of a millimetre over the 5 mm.
set_tests_properties(pick_and_place PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE ENVIRONMENT "FOVEA_BUILD_DIR=${CMAKE_BINARY_DIR}")

# The link emulator and both daemons across an emulated link between two network namespaces (root only).
add_subdirectory(net)
add_test(NAME cli_export_dataset COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/remote_server/capture/export_cli_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})

# evaluate.py --live-only's Table V section and its in-place page update (no daemons).
add_test(NAME evaluate_live_section COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/scripts/evaluate_live_test.py ${CMAKE_SOURCE_DIR})

# The contact sheet script end to end (renders one frame per scene, composes the PNG).
add_test(NAME contact_sheet COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/contact_sheet.sh
         ${CMAKE_BINARY_DIR}/contact_sheet_test.png 1)
set_tests_properties(contact_sheet PROPERTIES ENVIRONMENT "FOVEA_BIN_DIR=${CMAKE_BINARY_DIR}/bin")

if(FOVEA_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(bench_foveation bench/foveation_bench.cpp)
  fovea_target_options(bench_foveation)
  target_link_libraries(bench_foveation PRIVATE fovea_common fovea_test_support benchmark::benchmark)
  add_executable(bench_lod bench/lod_bench.cpp)
  fovea_target_options(bench_lod)
  target_link_libraries(bench_lod PRIVATE fovea_server_core fovea_common fovea_test_support benchmark::benchmark)
  add_executable(bench_handoff bench/handoff_bench.cpp)
  fovea_target_options(bench_handoff)
  target_link_libraries(bench_handoff PRIVATE fovea_client_core fovea_test_support benchmark::benchmark)
  add_executable(bench_robot bench/robot_bench.cpp)
  fovea_target_options(bench_robot)
  target_link_libraries(bench_robot PRIVATE fovea_client_core fovea_server_core benchmark::benchmark)
  add_executable(bench_capture bench/capture_bench.cpp)
  fovea_target_options(bench_capture)
  target_link_libraries(bench_capture PRIVATE fovea_server_core fovea_test_support benchmark::benchmark)
  add_executable(bench_codec bench/codec_bench.cpp)
  fovea_target_options(bench_codec)
  target_link_libraries(bench_codec PRIVATE fovea_common fovea_test_support nlohmann_json::nlohmann_json)
  add_executable(bench_rate_levels bench/rate_levels_bench.cpp)
  fovea_target_options(bench_rate_levels)
  target_link_libraries(bench_rate_levels PRIVATE fovea_server_core fovea_test_support)
  add_executable(bench_reuse bench/reuse_bench.cpp)
  fovea_target_options(bench_reuse)
  target_link_libraries(bench_reuse PRIVATE fovea_server_core fovea_common fovea_test_support benchmark::benchmark)
  add_executable(bench_fusion bench/fusion_bench.cpp)
  fovea_target_options(bench_fusion)
  target_link_libraries(bench_fusion PRIVATE fovea_server_core fovea_test_support benchmark::benchmark)
  add_executable(bench_tls bench/tls_bench.cpp)
  fovea_target_options(bench_tls)
  target_link_libraries(bench_tls PRIVATE fovea_tls fovea_test_support)
  add_executable(bench_raycaster bench/raycaster_bench.cpp)
  fovea_target_options(bench_raycaster)
  target_link_libraries(bench_raycaster PRIVATE fovea_server_core benchmark::benchmark)
endif()

# Installing and packaging: cmake --install into a temporary DESTDIR for /usr/local and a custom
# prefix (systemd-analyze verify/security on the installed units, sysusers/tmpfiles applied), and the
# .deb that CPack builds, checked with dpkg-deb.
add_test(NAME install_layout COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/install_test.sh ${CMAKE_BINARY_DIR})
set_tests_properties(install_layout PROPERTIES TIMEOUT 120)
add_test(NAME package_deb COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/package_test.sh ${CMAKE_BINARY_DIR})
set_tests_properties(package_deb PROPERTIES TIMEOUT 300)

# The daemons' command line: --help/--version of every tool, loopback-only without a key, exit 1
# with the reason for a run without frames, silent gaze warned, progress lines (ports 25500-25540).
add_test(NAME cli_daemons COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/daemon_cli_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${PROJECT_VERSION})
set_tests_properties(cli_daemons PROPERTIES TIMEOUT 120)

# scripts/demo.sh (port 25600) and scripts/demo_oneshot.sh as a new user runs them.
add_test(NAME demo_scripts COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/demo_test.sh ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
set_tests_properties(demo_scripts PROPERTIES TIMEOUT 240 RESOURCE_LOCK loopback_streaming
                     ENVIRONMENT "FOVEA_BUILD_DIR=${CMAKE_BINARY_DIR}")

# Every picture in docs/images comes from a script; scripts/snapshots.sh makes them (port 25700).
add_test(NAME docs_images COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/docs_images_test.sh ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
set_tests_properties(docs_images PROPERTIES TIMEOUT 240 SKIP_RETURN_CODE 77 RESOURCE_LOCK loopback_streaming
                     ENVIRONMENT "FOVEA_BUILD_DIR=${CMAKE_BINARY_DIR}")
