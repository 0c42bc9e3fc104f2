# The renderer, one file per stage (README.md, "Layout").
add_library(bv_render STATIC
  bv_tf.c bv_scene.c bv_scene_fields.c bv_scene_value.c bv_camera.c bv_tf_table.c bv_clip.c bv_figures.c bv_classify.c bv_slice.c bv_ray.c bv_footprint.c bv_lod.c bv_march.c
  bv_cells.c bv_wide.c bv_shadow.c bv_tile.c bv_schedule.c bv_hostq.c bv_keep.c bv_frame.c)
target_include_directories(bv_render PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bv_render PUBLIC bv_store PRIVATE bv_warnings PkgConfig::CJSON PkgConfig::XXHASH)

