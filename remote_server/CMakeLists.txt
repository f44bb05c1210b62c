# fovea_server_core: everything of the remote site but main(); remote_server: the daemon.
add_library(fovea_server_core STATIC
  src/oneshot.cpp
  src/frame_pipeline.cpp
  src/part_cache.cpp
  src/config.cpp
  src/progress.cpp
  src/map_source.cpp
  src/net/server.cpp
  src/net/operator_registry.cpp
  src/net/operator_pipeline.cpp
  src/profile_registry.cpp
  src/robot/robot_service.cpp
  src/gaze/embree_util.cpp
  src/gaze/raycaster.cpp
  src/gaze/live_raycaster.cpp
  src/robot/simulated_panda.cpp
  src/robot/arbiter.cpp
  src/capture/frame.cpp
  src/capture/source_config.cpp
  src/capture/dataset_common.cpp
  src/capture/image_io.cpp
  src/capture/frames_source.cpp
  src/capture/tum.cpp
  src/capture/klg.cpp
  src/capture/scene_model.cpp
  src/capture/synthetic_noise.cpp
  src/capture/synthetic_raster.cpp
  src/capture/synthetic_source.cpp
  src/fusion/surfel_map.cpp
  src/fusion/fusion_map_source.cpp
  src/fusion/live_lod.cpp
  src/fusion/tracker.cpp
)
# Rate control and region reuse (issue 18): pure, no Asio.
target_sources(fovea_server_core PRIVATE
  src/rate/quality.cpp
  src/rate/path_estimate.cpp
  src/rate/tcp_info.cpp
  src/rate/controller.cpp
  src/rate/reuse.cpp
  src/rate/cell_versions.cpp
  src/rate/operator_rate.cpp
)
fovea_target_options(fovea_server_core)
target_include_directories(fovea_server_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_server_core
  PUBLIC fovea_common yaml-cpp
  PRIVATE fovea_tls embree nlohmann_json::nlohmann_json Threads::Threads spdlog::spdlog Boost::boost ZLIB::ZLIB
          opencv_core opencv_imgcodecs opencv_imgproc)
target_include_directories(fovea_server_core SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# Live capture (OpenNI2) when Debian's libopenni2-dev is installed; a stub that says so otherwise.
find_path(OPENNI2_INCLUDE_DIR OpenNI.h PATH_SUFFIXES openni2)
find_library(OPENNI2_LIBRARY OpenNI2)
if(OPENNI2_INCLUDE_DIR AND OPENNI2_LIBRARY)
  message(STATUS "OpenNI2: ${OPENNI2_LIBRARY} (live capture enabled)")
  target_sources(fovea_server_core PRIVATE src/capture/openni2_source.cpp)
  target_include_directories(fovea_server_core SYSTEM PRIVATE ${OPENNI2_INCLUDE_DIR})
  target_link_libraries(fovea_server_core PRIVATE ${OPENNI2_LIBRARY})
else()
  message(STATUS "OpenNI2: not found (live capture disabled)")
  target_sources(fovea_server_core PRIVATE src/capture/openni2_stub.cpp)
endif()

add_executable(remote_server src/main.cpp)
fovea_target_options(remote_server)
target_link_libraries(remote_server PRIVATE fovea_version fovea_server_core Boost::program_options spdlog::spdlog)
# Where an installed server looks for its profiles when none are configured (config.cpp).
# The noise model's per-row loop vectorizes only when sqrt need not set errno and compares may not trap.
set_source_files_properties(src/capture/synthetic_noise.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
set_source_files_properties(src/config.cpp PROPERTIES COMPILE_DEFINITIONS "FOVEA_INSTALL_PREFIX=\"${CMAKE_INSTALL_PREFIX}\"")
