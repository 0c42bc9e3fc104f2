add_library(bv_formats STATIC raw/bv_raw.c gen/bv_gen.c image/bv_image.c)
target_include_directories(bv_formats PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/raw ${CMAKE_CURRENT_SOURCE_DIR}/gen ${CMAKE_CURRENT_SOURCE_DIR}/image)
target_link_libraries(bv_formats PUBLIC bv_store PRIVATE bv_warnings PkgConfig::PNG)

if(BV_WITH_OPENVDB)
  # A shared library that bricktool loads only for .vdb input: linking
  # OpenVDB and its dependencies into bricktool costs every run of it tens of
  # milliseconds of symbol binding before main.
  add_library(bv_vdb SHARED vdb/bv_vdb.cc vdb/bv_vdb_slices.c)
  target_include_directories(bv_vdb PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/vdb)
  target_link_libraries(bv_vdb PUBLIC bv_store PRIVATE bv_warnings OpenVDB::openvdb)
  # The copy of bv_store inside stays private to the library.
  target_link_options(bv_vdb PRIVATE -Wl,--exclude-libs,ALL)
  target_compile_definitions(bv_vdb PUBLIC BV_HAVE_OPENVDB)
endif()
