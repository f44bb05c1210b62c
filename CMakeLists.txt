cmake_minimum_required(VERSION 3.22)
# C is enabled because PCL's CMake config pulls in VTK, whose MPI target needs it.
project(Fovea VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake)
include(FoveaOptions)

option(FOVEA_BUILD_TESTS "Build the test suite" ON)
option(FOVEA_BUILD_BENCHMARKS "Build the benchmarks" ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PCL 1.12 REQUIRED COMPONENTS common io octree kdtree search filters)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS program_options)
find_package(embree 3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto SSL)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs imgproc)
find_package(zstd REQUIRED)
find_package(draco REQUIRED)
find_package(Threads REQUIRED)

# Where the real test data lives: ../shared/data next to the project root (overridable).
set(FOVEA_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Real RGB-D frames and point clouds")

# The install directories (GNUInstallDirs) before the targets: the operator's web view is found in
# FOVEA_WEB_INSTALL_REL (relative to the prefix) when installed.
set(CMAKE_INSTALL_DOCDIR share/doc/fovea CACHE PATH "Documentation root")
include(GNUInstallDirs)
set(FOVEA_WEB_INSTALL_REL ${CMAKE_INSTALL_DATADIR}/fovea/web)

add_subdirectory(common)
add_subdirectory(remote_server)
add_subdirectory(operator_client)

if(FOVEA_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

# cmake --install [--prefix P]: the three tools, configs, systemd units (paths from the install
# dirs), sysusers.d and tmpfiles.d (the prefix given at install time decides: cmake/FoveaInstall.cmake),
# the docs and the web view (<prefix>/share/fovea/web).
install(TARGETS remote_server operator_client fovea_handoff_reader RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
set(FOVEA_CONFIG_INSTALL_DIR "" CACHE STRING
    "Config directory for cmake --install (absolute, or relative to the prefix); empty = /etc/fovea for the prefixes /usr and /usr/local, <prefix>/etc/fovea otherwise")
install(CODE "set(FOVEA_SOURCE_DIR \"${CMAKE_SOURCE_DIR}\")
set(FOVEA_BINARY_DIR \"${CMAKE_BINARY_DIR}\")
set(FOVEA_CONFIG_INSTALL_DIR \"${FOVEA_CONFIG_INSTALL_DIR}\")
set(FOVEA_BINDIR_REL \"${CMAKE_INSTALL_BINDIR}\")
set(FOVEA_DOCDIR_REL \"${CMAKE_INSTALL_DOCDIR}\")")
install(SCRIPT cmake/FoveaInstall.cmake)
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs)
# The web view as the build assembled it (<build>/web: the page and npm's three.js, its licence).
install(DIRECTORY ${CMAKE_BINARY_DIR}/web/ DESTINATION ${FOVEA_WEB_INSTALL_REL})
include(FoveaPackage)
