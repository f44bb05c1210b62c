# Copies the web view into DST: the page from SRC and three.js's ES modules (and licence) from SRC/node_modules.
# Without node_modules (npm ci not run) the page is copied alone and the client refuses --web.
file(MAKE_DIRECTORY ${DST})
foreach(f index.html app.js)
  file(COPY_FILE ${SRC}/${f} ${DST}/${f} ONLY_IF_DIFFERENT)
endforeach()
set(three ${SRC}/node_modules/three/build)
if(EXISTS ${three}/three.module.js)
  foreach(f three.module.js three.core.js)
    file(COPY_FILE ${three}/${f} ${DST}/${f} ONLY_IF_DIFFERENT)
  endforeach()
  file(COPY_FILE ${three}/../LICENSE ${DST}/three.LICENSE ONLY_IF_DIFFERENT)  # MIT: ships with the copy
else()
  message(WARNING "web view: ${three} missing; run scripts/setup.sh (npm ci in operator_client/web)")
endif()
