pkg_check_modules(CMOCKA REQUIRED IMPORTED_TARGET cmocka)

add_library(bv_test_util STATIC bv_test_util.c)
target_link_libraries(bv_test_util PUBLIC bv_formats bv_store PkgConfig::CMOCKA PRIVATE bv_warnings)

function(bv_add_test name)
  add_executable(${name} ${name}.c)
  target_link_libraries(${name} PRIVATE bv_test_util bv_warnings ${ARGN})
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES TIMEOUT 300)
endfunction()

bv_add_test(test_file_roundtrip)
bv_add_test(test_build_bruteforce)
bv_add_test(test_file_malformed)
bv_add_test(test_bricktool_cli)
target_compile_definitions(test_bricktool_cli PRIVATE BRICKTOOL_PATH="$<TARGET_FILE:bricktool>")
add_dependencies(test_bricktool_cli bricktool)
