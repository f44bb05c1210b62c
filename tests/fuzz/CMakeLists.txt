# Stand-alone build of the codec sources with clang's libFuzzer and sanitizers (scripts/fuzz.sh):
#   cmake -S tests/fuzz -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang
# Only the codec translation units are compiled, so that the instrumented build stays small.
cmake_minimum_required(VERSION 3.22)
project(FoveaFuzz LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz build needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
endif()
set(FOVEA_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../..)
set(FOVEA_SANITIZERS "address,undefined" CACHE STRING "sanitizers for the fuzz build")

find_package(PCL 1.12 REQUIRED COMPONENTS common io octree)
find_package(ZLIB REQUIRED)
find_package(zstd REQUIRED)
find_package(draco REQUIRED)
find_package(Threads REQUIRED)

set(CODEC_SOURCES
  ${FOVEA_ROOT}/common/src/bytes.cpp
  ${FOVEA_ROOT}/common/src/parallel.cpp
  ${FOVEA_ROOT}/common/src/codec/codec.cpp
  ${FOVEA_ROOT}/common/src/codec/raw_codec.cpp
  ${FOVEA_ROOT}/common/src/codec/pcl_octree_codec.cpp
  ${FOVEA_ROOT}/common/src/codec/draco_codec.cpp
  ${FOVEA_ROOT}/common/src/codec/entropy.cpp
  ${FOVEA_ROOT}/common/src/codec/fovea_settings.cpp
  ${FOVEA_ROOT}/common/src/codec/fovea_encoder.cpp
  ${FOVEA_ROOT}/common/src/codec/fovea_decoder.cpp
  ${FOVEA_ROOT}/common/src/codec/octree_kernels.cpp)

add_library(fovea_codec_fuzz STATIC ${CODEC_SOURCES})
target_include_directories(fovea_codec_fuzz PUBLIC ${FOVEA_ROOT}/common/include)
target_include_directories(fovea_codec_fuzz SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(fovea_codec_fuzz PRIVATE ${PCL_DEFINITIONS})
target_compile_options(fovea_codec_fuzz PRIVATE -g -O1 -fno-omit-frame-pointer -fsanitize=${FOVEA_SANITIZERS},fuzzer-no-link
                       -fno-sanitize-recover=all -Wall -Wextra -Werror -Wno-deprecated-declarations)
target_link_libraries(fovea_codec_fuzz PUBLIC ZLIB::ZLIB zstd::libzstd_shared draco::draco Threads::Threads ${PCL_LIBRARIES})

add_executable(fovea_decode_fuzz fovea_decode_fuzz.cpp)
target_compile_options(fovea_decode_fuzz PRIVATE -g -O1 -fsanitize=${FOVEA_SANITIZERS},fuzzer -fno-sanitize-recover=all)
target_link_options(fovea_decode_fuzz PRIVATE -fsanitize=${FOVEA_SANITIZERS},fuzzer)
target_link_libraries(fovea_decode_fuzz PRIVATE fovea_codec_fuzz)

add_executable(fovea_fuzz_seeds fovea_fuzz_seeds.cpp)
target_compile_options(fovea_fuzz_seeds PRIVATE -g -O1 -fsanitize=${FOVEA_SANITIZERS} -fno-sanitize-recover=all)
target_link_options(fovea_fuzz_seeds PRIVATE -fsanitize=${FOVEA_SANITIZERS})
target_link_libraries(fovea_fuzz_seeds PRIVATE fovea_codec_fuzz)
