# fovea_client_core: everything of the operator site but main(); operator_client: the daemon.
add_library(fovea_client_core STATIC
  src/offline_decode.cpp
  src/config.cpp
  src/progress.cpp
  src/sync_buffer.cpp
  src/gaze/scripted_gaze.cpp
  src/gaze/trace_gaze.cpp
  src/gaze/udp_gaze.cpp
  src/gaze/gaze_sources.cpp
  src/net/client.cpp
  src/net/connection.cpp
  src/net/frame_assembly.cpp
  src/net/run_stats.cpp
  src/net/task_scorer.cpp
  src/net/frame_dump.cpp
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
  PRIVATE fovea_tls nlohmann_json::nlohmann_json Threads::Threads spdlog::spdlog Boost::boost)

# fovea_client_bridge: the Foxglove WebSocket bridge and the live web view's server (Boost.Beast).
add_library(fovea_client_bridge STATIC
  src/bridge/foxglove_messages.cpp
  src/bridge/foxglove_bridge.cpp
)
fovea_target_options(fovea_client_bridge)
# find_web_root(): the web view installed with the binary (<bin>/../share/fovea/web), and where
# this build installs it.
set_source_files_properties(src/bridge/foxglove_bridge.cpp PROPERTIES COMPILE_DEFINITIONS
  "FOVEA_WEB_INSTALL_DIR=\"${CMAKE_INSTALL_PREFIX}/${FOVEA_WEB_INSTALL_REL}\";FOVEA_WEB_INSTALL_REL=\"${FOVEA_WEB_INSTALL_REL}\"")
target_link_libraries(fovea_client_bridge
  PUBLIC fovea_client_core
  PRIVATE nlohmann_json::nlohmann_json Threads::Threads spdlog::spdlog Boost::boost)

# The web view's files (page + three.js from operator_client/web/node_modules, installed by
# scripts/setup.sh with npm ci) copied next to the binaries: <build>/web, found as <bin>/../web,
# and installed from there to <prefix>/share/fovea/web (CMakeLists.txt at the top).
add_custom_target(fovea_web_view ALL
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_CURRENT_SOURCE_DIR}/web -DDST=${CMAKE_BINARY_DIR}/web
          -P ${CMAKE_CURRENT_SOURCE_DIR}/web/copy_web_view.cmake
  COMMENT "web view: copying the page and three.js into ${CMAKE_BINARY_DIR}/web"
  VERBATIM)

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
target_link_libraries(operator_client PRIVATE fovea_version fovea_client_core fovea_client_bridge Boost::program_options spdlog::spdlog)
add_dependencies(operator_client fovea_web_view)
if(FOVEA_WITH_VIEWER)
  target_link_libraries(operator_client PRIVATE fovea_client_viewer)
  target_compile_definitions(operator_client PRIVATE FOVEA_HAVE_VIEWER=1)
endif()

# The example handoff reader: only the C layout header and POSIX, like an engine plugin.
add_executable(fovea_handoff_reader tools/fovea_handoff_reader.cpp)
fovea_target_options(fovea_handoff_reader)
target_include_directories(fovea_handoff_reader PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_handoff_reader PRIVATE fovea_version)  # version.hpp: macros only, no library
