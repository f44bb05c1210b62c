# CPack: a Debian package (cpack -G DEB in the build directory) with prefix /usr, so the configs go to
# /etc/fovea (marked as conffiles: dpkg keeps local edits), the units to /usr/lib/systemd/system,
# sysusers.d/tmpfiles.d to /usr/lib; postinst creates the fovea user and /var/lib/fovea.
set(CPACK_PACKAGE_NAME fovea)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Foveated point-cloud streaming for telerobotics (remote_server, operator_client)")
set(CPACK_PACKAGE_CONTACT "Fovea maintainers <fovea@localhost>")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_GENERATOR DEB)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION net)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS systemd)
set(CPACK_STRIP_FILES ON)

# Every file cmake --install puts under /etc/fovea is a conffile.
file(GLOB_RECURSE _fovea_conf RELATIVE ${CMAKE_SOURCE_DIR}/config
     ${CMAKE_SOURCE_DIR}/config/profiles/* ${CMAKE_SOURCE_DIR}/config/gaze/*)
set(_conffiles "/etc/fovea/server.yaml\n/etc/fovea/client.yaml\n")
foreach(f IN LISTS _fovea_conf)
  string(APPEND _conffiles "/etc/fovea/${f}\n")
endforeach()
file(WRITE ${CMAKE_BINARY_DIR}/deb/conffiles "${_conffiles}")
configure_file(${CMAKE_SOURCE_DIR}/cmake/deb/postinst ${CMAKE_BINARY_DIR}/deb/postinst COPYONLY
               FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA "${CMAKE_BINARY_DIR}/deb/conffiles;${CMAKE_BINARY_DIR}/deb/postinst")
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION TRUE)
include(CPack)
