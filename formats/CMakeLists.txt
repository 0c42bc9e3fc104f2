add_library(bv_formats STATIC raw/bv_raw.c gen/bv_gen.c)
target_include_directories(bv_formats PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/raw ${CMAKE_CURRENT_SOURCE_DIR}/gen)
target_link_libraries(bv_formats PUBLIC bv_store PRIVATE bv_warnings)
