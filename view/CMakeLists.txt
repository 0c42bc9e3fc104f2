# The web viewer (README.md, "Viewing interactively"): the message checks
# (also the fuzz target's), the server on libwebsockets, the frame loop, and
# the page, compiled in from page/.
pkg_check_modules(LWS REQUIRED IMPORTED_TARGET libwebsockets)
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)

set(BV_PAGE_FILES ${CMAKE_CURRENT_SOURCE_DIR}/page/index.html ${CMAKE_CURRENT_SOURCE_DIR}/page/viewer.js
  ${CMAKE_CURRENT_SOURCE_DIR}/page/viewer.css)
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/bv_view_page.c
  COMMAND ${CMAKE_COMMAND} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/bv_view_page.c -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/page
    -P ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  DEPENDS ${BV_PAGE_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  COMMENT "Embedding the viewer's page")

add_library(bv_view_msg STATIC bv_view_msg.c)
target_include_directories(bv_view_msg PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bv_view_msg PUBLIC bv_render PRIVATE PkgConfig::CJSON bv_warnings)

add_library(bv_view STATIC bv_view.c bv_view_slices.c bv_view_server.c ${CMAKE_CURRENT_BINARY_DIR}/bv_view_page.c)
target_include_directories(bv_view PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bv_view PUBLIC bv_view_msg bv_render bv_store bv_formats
  PRIVATE PkgConfig::LWS PkgConfig::TURBOJPEG PkgConfig::CJSON MPI::MPI_C Threads::Threads bv_warnings)
