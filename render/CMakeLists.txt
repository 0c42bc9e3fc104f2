add_library(bv_render STATIC bv_tf.c bv_render.c bv_scene_json.c)
target_include_directories(bv_render PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bv_render PUBLIC bv_store PRIVATE bv_warnings PkgConfig::CJSON)

add_executable(brickrender brickrender.c)
target_link_libraries(brickrender PRIVATE bv_render bv_formats bv_store PkgConfig::CJSON bv_warnings)
