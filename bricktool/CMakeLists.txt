add_executable(bricktool bricktool.c bt_common.c bt_info.c bt_series.c)
target_link_libraries(bricktool PRIVATE bv_formats bv_store PkgConfig::CJSON bv_warnings ${CMAKE_DL_LIBS})
# The importers (formats/), loaded with dlopen on the first NRRD, NIfTI, TIFF,
# HDF5 or MRC input, from beside bricktool's build directory.
add_dependencies(bricktool bv_import)
file(RELATIVE_PATH import_rel ${CMAKE_CURRENT_BINARY_DIR} ${PROJECT_BINARY_DIR}/formats)
target_compile_definitions(bricktool PRIVATE
  BV_IMPORT_MODULE="$<TARGET_FILE_NAME:bv_import>" BV_IMPORT_MODULE_DIR="${import_rel}")
if(BV_WITH_OPENVDB)
  # Loaded with dlopen on first .vdb input, found through the run path.
  add_dependencies(bricktool bv_vdb)
  target_include_directories(bricktool PRIVATE ${PROJECT_SOURCE_DIR}/formats/vdb)
  # Where the module lies relative to bricktool's own directory.
  file(RELATIVE_PATH vdb_rel ${CMAKE_CURRENT_BINARY_DIR} ${PROJECT_BINARY_DIR}/formats)
  target_compile_definitions(bricktool PRIVATE BV_HAVE_OPENVDB
    BV_VDB_MODULE="$<TARGET_FILE_NAME:bv_vdb>" BV_VDB_MODULE_DIR="${vdb_rel}")
  target_link_libraries(bricktool PRIVATE ${CMAKE_DL_LIBS})
endif()
