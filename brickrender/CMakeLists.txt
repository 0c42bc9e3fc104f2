add_executable(brickrender brickrender.c br_opts.c br_frames.c br_watchdog.c)
target_link_libraries(brickrender PRIVATE bv_render bv_view bv_formats bv_store bv_common PkgConfig::CJSON
  bv_warnings)
