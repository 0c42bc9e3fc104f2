add_executable(bench_store bench_store.c)
target_link_libraries(bench_store PRIVATE bv_formats bv_store bv_warnings)
