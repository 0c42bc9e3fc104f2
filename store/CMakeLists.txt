add_library(bv_store STATIC
  bv_format.c bv_io.c bv_codec.c bv_file.c bv_writer.c bv_writer_level.c bv_reduce.c bv_levels.c bv_steps.c
  bv_store.c bv_blend.c bv_series.c bv_fetch_rma.c bv_fetch_rr.c)
target_include_directories(bv_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# Linked into the shared OpenVDB importer too.
set_target_properties(bv_store PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_link_libraries(bv_store PUBLIC bv_common
  PRIVATE bv_warnings PkgConfig::XXHASH PkgConfig::CJSON)
if(BV_WITH_ZSTD)
  target_compile_definitions(bv_store PRIVATE BV_HAVE_ZSTD)
  target_link_libraries(bv_store PRIVATE PkgConfig::ZSTD)
endif()
if(BV_WITH_BLOSC)
  target_compile_definitions(bv_store PRIVATE BV_HAVE_BLOSC)
  target_link_libraries(bv_store PRIVATE PkgConfig::BLOSC)
endif()
