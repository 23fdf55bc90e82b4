# cmake -DSRC=tests/web -DDST=build/tests/web -DNPM=npm -P NpmCi.cmake
# Installs the browser test's packages (package-lock.json) into the build
# tree, once per lock file. Without a registry the page test skips, so a
# failure here only fails when CI is set.
file(MAKE_DIRECTORY ${DST})
set(stamp ${DST}/node_modules/.vo-lock-copy.json)
if(EXISTS ${stamp})
  file(SHA256 ${stamp} have)
  file(SHA256 ${SRC}/package-lock.json want)
  if(have STREQUAL want)
    return()
  endif()
endif()
file(COPY ${SRC}/package.json ${SRC}/package-lock.json DESTINATION ${DST})
execute_process(COMMAND ${NPM} ci --no-audit --no-fund WORKING_DIRECTORY ${DST}
  RESULT_VARIABLE rc)
if(rc EQUAL 0)
  file(COPY_FILE ${SRC}/package-lock.json ${stamp})
elseif(DEFINED ENV{CI})
  message(FATAL_ERROR "npm ci failed in ${DST} (CI is set)")
else()
  message(WARNING "npm ci failed in ${DST}: the browser test will skip")
endif()
