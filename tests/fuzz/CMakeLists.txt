# Fuzz targets. Every target builds a replay driver (any compiler) that
# ctest runs over its seed corpus and over the inputs that must fail with a
# given error; with clang and BV_FUZZ=ON each also builds as a libFuzzer
# program (bench/fuzz.sh runs them).
set(BV_FUZZ_TARGETS brickfile decode tf scene raw nrrd nifti tiff hdf5 mrc zarr dicom view)
add_library(bv_fuzz_util STATIC bv_fuzz_util.c)
target_include_directories(bv_fuzz_util PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/store)
target_link_libraries(bv_fuzz_util PUBLIC bv_render bv_view_msg bv_import bv_formats bv_store PRIVATE bv_warnings)

add_executable(fuzz_mkcorpus fuzz_mkcorpus.c)
target_link_libraries(fuzz_mkcorpus PRIVATE bv_store bv_warnings)
target_include_directories(fuzz_mkcorpus PRIVATE ${PROJECT_SOURCE_DIR}/store)

foreach(t ${BV_FUZZ_TARGETS})
  add_executable(fuzz_${t}_replay fuzz_${t}.c fuzz_replay.c)
  target_link_libraries(fuzz_${t}_replay PRIVATE bv_fuzz_util bv_warnings)
  add_test(NAME fuzz_${t}_corpus
           COMMAND fuzz_${t}_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t} ${CMAKE_CURRENT_SOURCE_DIR}/bad/${t})
  add_test(NAME fuzz_${t}_bad COMMAND fuzz_${t}_replay --expect ${CMAKE_CURRENT_SOURCE_DIR}/bad/${t}/EXPECT)
  set_tests_properties(fuzz_${t}_corpus fuzz_${t}_bad PROPERTIES TIMEOUT 120)
  if(BV_ENABLE_ASAN)
    set_tests_properties(fuzz_${t}_corpus fuzz_${t}_bad PROPERTIES ENVIRONMENT
      "LSAN_OPTIONS=suppressions=${PROJECT_SOURCE_DIR}/tests/lsan.supp:fast_unwind_on_malloc=0")
  endif()
  if(BV_FUZZ)
    add_executable(fuzz_${t} fuzz_${t}.c)
    target_link_libraries(fuzz_${t} PRIVATE bv_fuzz_util bv_warnings)
    target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  endif()
endforeach()
