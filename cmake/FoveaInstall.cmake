# Run by cmake --install (install(SCRIPT)): everything whose place depends on the prefix given at
# install time (`cmake --install build --prefix P`, CPack, DESTDIR=...), not at configure time.
#   configs   -> /etc/fovea for the prefixes /usr and /usr/local, else P/etc/fovea
#                (FOVEA_CONFIG_INSTALL_DIR overrides: absolute, or relative to P)
#   units     -> P/lib/systemd/system, ExecStart/ReadOnlyPaths from the bin and config dirs
#   sysusers  -> P/lib/sysusers.d/fovea.conf, tmpfiles -> P/lib/tmpfiles.d/fovea.conf
# file(INSTALL) puts $DESTDIR in front of every absolute destination.
set(prefix "${CMAKE_INSTALL_PREFIX}")
string(REGEX REPLACE "/+$" "" prefix "${prefix}")
if(FOVEA_CONFIG_INSTALL_DIR)
  if(IS_ABSOLUTE "${FOVEA_CONFIG_INSTALL_DIR}")
    set(confdir "${FOVEA_CONFIG_INSTALL_DIR}")
  else()
    set(confdir "${prefix}/${FOVEA_CONFIG_INSTALL_DIR}")
  endif()
elseif(prefix STREQUAL "/usr" OR prefix STREQUAL "/usr/local")
  set(confdir "/etc/fovea")
else()
  set(confdir "${prefix}/etc/fovea")
endif()
set(FOVEA_CONFDIR "${confdir}")
set(FOVEA_BINDIR "${prefix}/${FOVEA_BINDIR_REL}")
set(FOVEA_DOCDIR "${prefix}/${FOVEA_DOCDIR_REL}")

file(INSTALL "${FOVEA_SOURCE_DIR}/config/server.yaml" "${FOVEA_SOURCE_DIR}/config/client.yaml"
     DESTINATION "${confdir}")
file(INSTALL "${FOVEA_SOURCE_DIR}/config/profiles" "${FOVEA_SOURCE_DIR}/config/gaze" DESTINATION "${confdir}")

set(gen "${FOVEA_BINARY_DIR}/install-generated/${prefix}")
foreach(unit fovea-remote.service fovea-operator.service)
  configure_file("${FOVEA_SOURCE_DIR}/config/systemd/${unit}.in" "${gen}/${unit}" @ONLY)
  file(INSTALL "${gen}/${unit}" DESTINATION "${prefix}/lib/systemd/system")
endforeach()
configure_file("${FOVEA_SOURCE_DIR}/config/systemd/fovea.sysusers" "${gen}/sysusers/fovea.conf" COPYONLY)
configure_file("${FOVEA_SOURCE_DIR}/config/systemd/fovea.tmpfiles" "${gen}/tmpfiles/fovea.conf" COPYONLY)
file(INSTALL "${gen}/sysusers/fovea.conf" DESTINATION "${prefix}/lib/sysusers.d")
file(INSTALL "${gen}/tmpfiles/fovea.conf" DESTINATION "${prefix}/lib/tmpfiles.d")
