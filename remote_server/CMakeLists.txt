# fovea_server_core: everything of the remote site but main(); remote_server: the daemon.
add_library(fovea_server_core STATIC
  src/oneshot.cpp
  src/config.cpp
  src/map_source.cpp
  src/net/server.cpp
  src/gaze/raycaster.cpp
  src/robot/simulated_panda.cpp
  src/robot/arbiter.cpp
)
fovea_target_options(fovea_server_core)
target_include_directories(fovea_server_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_server_core
  PUBLIC fovea_common
  PRIVATE embree nlohmann_json::nlohmann_json Threads::Threads spdlog::spdlog Boost::boost)

add_executable(remote_server src/main.cpp)
fovea_target_options(remote_server)
target_link_libraries(remote_server PRIVATE fovea_server_core Boost::program_options spdlog::spdlog)
