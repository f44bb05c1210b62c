# fovea_client_core: everything of the operator site but main(); operator_client: the daemon.
add_library(fovea_client_core STATIC
  src/offline_decode.cpp
  src/config.cpp
  src/sync_buffer.cpp
  src/gaze/scripted_gaze.cpp
  src/gaze/trace_gaze.cpp
  src/gaze/udp_gaze.cpp
  src/net/client.cpp
  src/teleop/controller.cpp
  src/teleop/udp_controller.cpp
  src/teleop/teleoperator.cpp
)
fovea_target_options(fovea_client_core)
target_include_directories(fovea_client_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_client_core
  PUBLIC fovea_common
  PRIVATE nlohmann_json::nlohmann_json Threads::Threads spdlog::spdlog Boost::boost)

add_executable(operator_client src/main.cpp)
fovea_target_options(operator_client)
target_link_libraries(operator_client PRIVATE fovea_client_core Boost::program_options spdlog::spdlog)
