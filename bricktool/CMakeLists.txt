add_executable(bricktool bricktool.c)
target_link_libraries(bricktool PRIVATE bv_formats bv_store PkgConfig::CJSON bv_warnings)
if(BV_WITH_OPENVDB)
  # Loaded with dlopen on first .vdb input, found through the run path.
  add_dependencies(bricktool bv_vdb)
  target_include_directories(bricktool PRIVATE ${PROJECT_SOURCE_DIR}/formats/vdb)
  target_compile_definitions(bricktool PRIVATE BV_HAVE_OPENVDB
    BV_VDB_MODULE="$<TARGET_FILE_NAME:bv_vdb>")
  target_link_libraries(bricktool PRIVATE ${CMAKE_DL_LIBS})
  set_target_properties(bricktool PROPERTIES BUILD_RPATH "$<TARGET_FILE_DIR:bv_vdb>")
endif()
