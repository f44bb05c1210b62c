# The emulated network link (scripts/netlink.sh, docs/NETWORK.md): fovea_linkem, the NFQUEUE delay
# and loss emulator, is built when libnetfilter_queue is there; the tests below skip without it
# (and without root or network namespaces).
find_package(PkgConfig)
if(PKG_CONFIG_FOUND)
  pkg_check_modules(NETFILTER_QUEUE IMPORTED_TARGET libnetfilter_queue)
endif()
if(NETFILTER_QUEUE_FOUND)
  add_executable(fovea_linkem linkem.cpp)
  fovea_target_options(fovea_linkem)
  target_link_libraries(fovea_linkem PRIVATE PkgConfig::NETFILTER_QUEUE)
else()
  message(STATUS "libnetfilter_queue not found: fovea_linkem not built, the link emulation tests will skip")
endif()

# The emulator on its own: RTT and loss across a 50 Mbit/s, 15 ms, 1 % link.
add_test(NAME linkem_selftest COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/linkem_selftest.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(linkem_selftest PROPERTIES TIMEOUT 60 RUN_SERIAL TRUE SKIP_REGULAR_EXPRESSION "SKIP: "
                     ENVIRONMENT "FOVEA_BUILD_DIR=${CMAKE_BINARY_DIR}")

# Both daemons across an emulated 20 Mbit/s, 20 ms, 0.1 % loss link between two network namespaces.
add_test(NAME link_emulation COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/link_emulation_test.sh
         ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR} ${FOVEA_DATA_DIR})
set_tests_properties(link_emulation PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE SKIP_REGULAR_EXPRESSION "SKIP: "
                     ENVIRONMENT "FOVEA_BUILD_DIR=${CMAKE_BINARY_DIR}")
