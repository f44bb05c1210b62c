# fovea_client_core: everything of the operator site but main(); operator_client: the daemon.
add_library(fovea_client_core STATIC
  src/offline_decode.cpp
  src/config.cpp
  src/progress.cpp
  src/sync_buffer.cpp
  src/gaze/scripted_gaze.cpp
  src/gaze/trace_gaze.cpp
  src/gaze/udp_gaze.cpp
  src/net/client.cpp
  src/teleop/controller.cpp
  src/teleop/udp_controller.cpp
  src/teleop/teleoperator.cpp
  src/handoff/texture_conversion.cpp
  src/handoff/shm_handoff.cpp
  src/handoff/frame_export.cpp
  src/viewer/camera.cpp
  src/viewer/frame_store.cpp
  src/viewer/robot_figure.cpp
)
fovea_target_options(fovea_client_core)
target_include_directories(fovea_client_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_client_core
  PUBLIC fovea_common
  PRIVATE nlohmann_json::nlohmann_json Threads::Threads spdlog::spdlog Boost::boost)

# fovea_client_viewer: the OpenGL side of the viewer (window, renderer, offscreen snapshots).
option(FOVEA_WITH_VIEWER "Build the desktop viewer and snapshots (GLFW, OpenGL, EGL, libpng)" ON)
if(FOVEA_WITH_VIEWER)
  set(OpenGL_GL_PREFERENCE GLVND)
  find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
  find_package(glfw3 3.3 REQUIRED)
  find_package(PNG REQUIRED)
  add_library(fovea_client_viewer STATIC
    src/viewer/renderer.cpp
    src/viewer/snapshot.cpp
    src/viewer/window.cpp
  )
  fovea_target_options(fovea_client_viewer)
  target_link_libraries(fovea_client_viewer
    PUBLIC fovea_client_core
    PRIVATE OpenGL::OpenGL OpenGL::EGL glfw PNG::PNG spdlog::spdlog)
endif()

add_executable(operator_client src/main.cpp)
fovea_target_options(operator_client)
target_link_libraries(operator_client PRIVATE fovea_version fovea_client_core Boost::program_options spdlog::spdlog)
if(FOVEA_WITH_VIEWER)
  target_link_libraries(operator_client PRIVATE fovea_client_viewer)
  target_compile_definitions(operator_client PRIVATE FOVEA_HAVE_VIEWER=1)
endif()

# The example handoff reader: only the C layout header and POSIX, like an engine plugin.
add_executable(fovea_handoff_reader tools/fovea_handoff_reader.cpp)
fovea_target_options(fovea_handoff_reader)
target_include_directories(fovea_handoff_reader PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_handoff_reader PRIVATE fovea_version)  # version.hpp: macros only, no library
