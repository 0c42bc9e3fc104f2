add_executable(bricktool bricktool.c)
target_link_libraries(bricktool PRIVATE bv_formats bv_store PkgConfig::CJSON bv_warnings)
