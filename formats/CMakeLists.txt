add_library(bv_formats STATIC raw/bv_raw.c gen/bv_gen.c image/bv_image.c)
target_include_directories(bv_formats PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/raw ${CMAKE_CURRENT_SOURCE_DIR}/gen ${CMAKE_CURRENT_SOURCE_DIR}/image)
target_link_libraries(bv_formats PUBLIC bv_store PRIVATE bv_warnings PkgConfig::PNG)
