# The project version and git commit for every tool's --version (fovea/common/version.hpp), rewritten
# at each build when the commit changes. Only the tools' main files include it (fovea_version).
set(FOVEA_GENERATED_INCLUDE_DIR ${CMAKE_BINARY_DIR}/generated/include CACHE INTERNAL "")
add_custom_target(fovea_version_header
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DVERSION=${PROJECT_VERSION}
          -DOUT=${FOVEA_GENERATED_INCLUDE_DIR}/fovea/common/version_generated.hpp -P ${CMAKE_SOURCE_DIR}/cmake/FoveaVersion.cmake
  BYPRODUCTS ${FOVEA_GENERATED_INCLUDE_DIR}/fovea/common/version_generated.hpp
  COMMENT "" VERBATIM)
add_library(fovea_version INTERFACE)
target_include_directories(fovea_version INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include ${FOVEA_GENERATED_INCLUDE_DIR})
add_dependencies(fovea_version fovea_version_header)

# fovea_common: foveation model, partition, sampling, codecs, metrics, frames, cloud files, Panda kinematics.
add_library(fovea_common STATIC
  src/foveation.cpp
  src/profile_io.cpp
  src/yaml_config.cpp
  src/daemon.cpp
  src/partition.cpp
  src/foveate.cpp
  src/sampling.cpp
  src/lod_map.cpp
  src/cloud_tiles.cpp
  src/frames.cpp
  src/metrics.cpp
  src/acuity_error.cpp
  src/cloud_io.cpp
  src/bytes.cpp
  src/parallel.cpp
  src/file_checks.cpp
  src/install_paths.cpp
  src/net/tls_config.cpp
  src/protocol/messages.cpp
  src/protocol/auth.cpp
  src/protocol/validate.cpp
  src/protocol/socket_counters.cpp
  src/protocol/dispersion.cpp
  src/protocol/probe_train.cpp
  src/robot/panda.cpp
  src/robot/dls.cpp
  src/codec/codec.cpp
  src/codec/raw_codec.cpp
  src/codec/pcl_octree_codec.cpp
  src/codec/entropy.cpp
  src/codec/fovea_settings.cpp
  src/codec/fovea_encoder.cpp
  src/codec/fovea_decoder.cpp
  src/codec/octree_kernels.cpp
  src/codec/draco_codec.cpp
)
fovea_target_options(fovea_common)
target_include_directories(fovea_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fovea_common
  PUBLIC Eigen3::Eigen yaml-cpp Boost::program_options
  PRIVATE ZLIB::ZLIB OpenSSL::Crypto spdlog::spdlog zstd::libzstd_shared draco::draco Threads::Threads ${PCL_LIBRARIES})
target_include_directories(fovea_common SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(fovea_common PRIVATE ${PCL_DEFINITIONS})

# fovea_tls: TLS 1.3 with mutual authentication over Asio SSL streams (OpenSSL's libssl), linked
# only by the daemons' network code.
add_library(fovea_tls STATIC src/net/tls.cpp)
fovea_target_options(fovea_tls)
target_link_libraries(fovea_tls PUBLIC fovea_common Boost::boost OpenSSL::SSL OpenSSL::Crypto)

# Large test maps for the benchmarks (scripts/bench_stream.sh --tiles N).
add_executable(fovea_tile_map tools/fovea_tile_map.cpp)
fovea_target_options(fovea_tile_map)
target_link_libraries(fovea_tile_map PRIVATE fovea_common)
