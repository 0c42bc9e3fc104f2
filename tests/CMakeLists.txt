pkg_check_modules(CMOCKA REQUIRED IMPORTED_TARGET cmocka)

add_library(bv_test_util STATIC bv_test_util.c tu_mpi.c)
target_link_libraries(bv_test_util PUBLIC bv_formats bv_store PkgConfig::CMOCKA PRIVATE bv_warnings)

function(bv_add_test name)
  add_executable(${name} ${name}.c)
  target_link_libraries(${name} PRIVATE bv_test_util bv_warnings ${ARGN})
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES TIMEOUT 300)
  if(BV_ENABLE_ASAN)
    set_tests_properties(${name} PROPERTIES ENVIRONMENT
      "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp:fast_unwind_on_malloc=0")
  endif()
endfunction()

bv_add_test(test_file_roundtrip)
bv_add_test(test_build_bruteforce)
bv_add_test(test_file_malformed)
bv_add_test(test_levels)
bv_add_test(test_bricktool_cli)
target_compile_definitions(test_bricktool_cli PRIVATE BRICKTOOL_PATH="$<TARGET_FILE:bricktool>")
add_dependencies(test_bricktool_cli bricktool)

# MPI tests run under mpirun as root (CI runs as root) with oversubscription;
# sanitizer options are forwarded to the ranks, with Open MPI's own
# allocations that live until exit suppressed.
set(BV_MPI_ENV "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_rmaps_base_oversubscribe=1")
set(BV_MPI_FLAGS --oversubscribe)
if(BV_ENABLE_ASAN)
  list(APPEND BV_MPI_ENV "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp:fast_unwind_on_malloc=0")
  list(APPEND BV_MPI_FLAGS -x LSAN_OPTIONS)
endif()

# The distributed store under 1, 2, 3 and 4 ranks (4 oversubscribes 2 cores).
add_executable(test_store_mpi test_store_mpi.c)
target_link_libraries(test_store_mpi PRIVATE bv_test_util bv_warnings)
foreach(np 1 2 3 4)
  add_test(NAME test_store_mpi_np${np}
           COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${np} ${BV_MPI_FLAGS}
                   ${MPIEXEC_PREFLAGS} $<TARGET_FILE:test_store_mpi> ${MPIEXEC_POSTFLAGS})
  set_tests_properties(test_store_mpi_np${np} PROPERTIES TIMEOUT 180 PROCESSORS 2
    ENVIRONMENT "${BV_MPI_ENV}")
endforeach()

# A store library built without c-blosc, to check that files claiming a
# codec the build lacks are refused.
get_target_property(BV_STORE_SOURCES bv_store SOURCES)
list(TRANSFORM BV_STORE_SOURCES PREPEND ${PROJECT_SOURCE_DIR}/store/)
add_library(bv_store_noblosc STATIC ${BV_STORE_SOURCES})
target_include_directories(bv_store_noblosc PUBLIC ${PROJECT_SOURCE_DIR}/store)
target_compile_definitions(bv_store_noblosc PRIVATE BV_HAVE_ZSTD)
target_link_libraries(bv_store_noblosc PUBLIC bv_common
  PRIVATE bv_warnings PkgConfig::XXHASH PkgConfig::CJSON PkgConfig::ZSTD)
add_executable(test_store_codec_missing test_store_codec_missing.c)
add_library(tu_mpi_noblosc STATIC tu_mpi.c)
target_link_libraries(tu_mpi_noblosc PUBLIC bv_store_noblosc PkgConfig::CMOCKA PRIVATE bv_warnings)
target_link_libraries(test_store_codec_missing PRIVATE tu_mpi_noblosc bv_store_noblosc PkgConfig::CMOCKA bv_warnings)
add_test(NAME test_store_codec_missing
         COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} 2 ${BV_MPI_FLAGS}
                 $<TARGET_FILE:test_store_codec_missing>)
set_tests_properties(test_store_codec_missing PROPERTIES TIMEOUT 120 PROCESSORS 2
  ENVIRONMENT "${BV_MPI_ENV}")

add_library(tu_render STATIC tu_render.c)
target_link_libraries(tu_render PUBLIC bv_test_util bv_render PRIVATE bv_warnings)
bv_add_test(test_scene bv_render)
bv_add_test(test_render_analytic tu_render)
set_tests_properties(test_render_analytic PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")
bv_add_test(test_render_accuracy tu_render)
set_tests_properties(test_render_accuracy PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")
bv_add_test(test_render_clip tu_render)
set_tests_properties(test_render_clip PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")
bv_add_test(test_render_shade tu_render)
set_tests_properties(test_render_shade PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")
bv_add_test(test_render_shadow tu_render)
set_tests_properties(test_render_shadow PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")
bv_add_test(test_render_adaptive tu_render)
set_tests_properties(test_render_adaptive PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")
bv_add_test(test_render_lod tu_render)
set_tests_properties(test_render_lod PROPERTIES ENVIRONMENT "${BV_MPI_ENV}")

add_executable(test_render_mpi test_render_mpi.c)
target_link_libraries(test_render_mpi PRIVATE bv_test_util bv_render bv_warnings)
# test_render_mpi_np*: the transport auto chooses (one-sided on one node);
# test_render_mpi_rr_np*: the two-sided one on one node too (across nodes,
# where auto chooses it: test_nodes_mpi).
foreach(case 1:auto 2:auto 3:auto 4:auto 2:rr 3:rr)
  string(REPLACE ":" ";" c ${case})
  list(GET c 0 np)
  list(GET c 1 tr)
  set(name test_render_mpi_np${np})
  if(tr STREQUAL rr)
    set(name test_render_mpi_rr_np${np})
  endif()
  add_test(NAME ${name}
           COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${np} ${BV_MPI_FLAGS}
                   $<TARGET_FILE:test_render_mpi>)
  set_tests_properties(${name} PROPERTIES TIMEOUT 180 PROCESSORS 2
    ENVIRONMENT "${BV_MPI_ENV};BV_TEST_TRANSPORT=${tr}")
endforeach()

# The harness itself: a test that fails on the last rank while the others
# wait in a barrier must end the job at once with that rank's message, not
# hang until the timeout.
add_executable(test_mpi_harness test_mpi_harness.c)
target_link_libraries(test_mpi_harness PRIVATE bv_test_util bv_warnings)
add_test(NAME test_mpi_harness_np2
         COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} 2 ${BV_MPI_FLAGS}
                 $<TARGET_FILE:test_mpi_harness>)
set_tests_properties(test_mpi_harness_np2 PROPERTIES TIMEOUT 60 PROCESSORS 2
  ENVIRONMENT "${BV_MPI_ENV}"
  PASS_REGULAR_EXPRESSION "rank 1: a test failed here.*"
  FAIL_REGULAR_EXPRESSION "reached the end")

add_test(NAME test_faults
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_faults.sh $<TARGET_FILE:bricktool>
                 $<TARGET_FILE:brickrender> ${MPIEXEC_EXECUTABLE})
set_tests_properties(test_faults PROPERTIES TIMEOUT 300 PROCESSORS 2
  ENVIRONMENT "${BV_MPI_ENV}")

if(BV_WITH_OPENVDB)
  bv_add_test(test_vdb_import bv_vdb)
  # The real sample files live in the workplace's shared data, beside the
  # checkout; the test exists only where they do.
  set(BV_SHARED_VDB ${PROJECT_SOURCE_DIR}/../shared/data/vdb)
  if(EXISTS ${BV_SHARED_VDB}/smoke.vdb AND EXISTS ${BV_SHARED_VDB}/sphere.vdb)
    add_test(NAME test_vdb_real_files
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_vdb_real.sh $<TARGET_FILE:bricktool>
                     $<TARGET_FILE:brickrender> ${BV_SHARED_VDB})
    set_tests_properties(test_vdb_real_files PROPERTIES TIMEOUT 120 ENVIRONMENT "${BV_MPI_ENV}")
  endif()
endif()

add_test(NAME test_brickrender_cli
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_brickrender_cli.sh $<TARGET_FILE:bricktool>
                 $<TARGET_FILE:brickrender>)
set_tests_properties(test_brickrender_cli PROPERTIES TIMEOUT 120 ENVIRONMENT "${BV_MPI_ENV}")

# The Python reader (python/), with Debian's python3 and its numpy, zstandard,
# blosc, xxhash and pytest (scripts/deps.sh installs them).
find_program(BV_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT BV_PYTHON3)
  find_program(BV_PYTHON3 python3 REQUIRED)
endif()
add_test(NAME test_python_reader
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${PROJECT_SOURCE_DIR}/python/tests)
set_tests_properties(test_python_reader PROPERTIES TIMEOUT 300 PROCESSORS 2
  ENVIRONMENT "PYTHONPATH=${PROJECT_SOURCE_DIR}/python;BRICKTOOL=$<TARGET_FILE:bricktool>;BV_FUZZ_DIR=${CMAKE_CURRENT_SOURCE_DIR}/fuzz;PYTHONDONTWRITEBYTECODE=1;MPIEXEC=${MPIEXEC_EXECUTABLE};${BV_MPI_ENV}")

# Users' formats: bricktool build against each format's own Python library.
set(BV_SHARED_DATA ${PROJECT_SOURCE_DIR}/../shared/data)
add_test(NAME test_formats
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_formats.py)
set_tests_properties(test_formats PROPERTIES TIMEOUT 600
  ENVIRONMENT "PYTHONPATH=${PROJECT_SOURCE_DIR}/python;BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;BV_DATA=${BV_SHARED_DATA};PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV}")

add_test(NAME test_slices
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_slices.py)
set_tests_properties(test_slices PROPERTIES TIMEOUT 300 PROCESSORS 2
  ENVIRONMENT "BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;MPIEXEC=${MPIEXEC_EXECUTABLE};PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV}")

# The sanitizer pass (several times slower) runs a subset of the time-step,
# DICOM and frame cases (BV_QUICK); the Release pass runs them all.
set(BV_QUICK_ENV "")
if(BV_ENABLE_ASAN)
  set(BV_QUICK_ENV "BV_QUICK=1")
endif()
add_test(NAME test_dicom
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_dicom.py)
set_tests_properties(test_dicom PROPERTIES TIMEOUT 300
  ENVIRONMENT "BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV};${BV_QUICK_ENV}")

add_test(NAME test_frame
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_frame.py)
set_tests_properties(test_frame PROPERTIES TIMEOUT 300
  ENVIRONMENT "BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV};${BV_QUICK_ENV}")

add_test(NAME test_missing
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_missing.py)
set_tests_properties(test_missing PROPERTIES TIMEOUT 300
  ENVIRONMENT "BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV};${BV_QUICK_ENV}")

add_test(NAME test_steps
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_steps.py)
set_tests_properties(test_steps PROPERTIES TIMEOUT 300 PROCESSORS 2
  ENVIRONMENT "BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;MPIEXEC=${MPIEXEC_EXECUTABLE};PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV};${BV_QUICK_ENV}")

add_subdirectory(fuzz)

# The viewer (brickrender --serve): its protocol from a script (Debian's
# python3-websocket and python3-pil), and its page in Debian's chromium
# driven by puppeteer-core (tests/browser: scripts/install_browser_test.sh
# installs it; without it the test fails, it is never skipped).
add_test(NAME test_view_protocol
         COMMAND ${BV_PYTHON3} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_view_protocol.py)
set_tests_properties(test_view_protocol PROPERTIES TIMEOUT 300
  ENVIRONMENT "BRICKTOOL=$<TARGET_FILE:bricktool>;BRICKRENDER=$<TARGET_FILE:brickrender>;MPIEXEC=${MPIEXEC_EXECUTABLE};PYTHONDONTWRITEBYTECODE=1;${BV_MPI_ENV}")
find_program(BV_NODE node)
if(NOT BV_NODE)
  set(BV_NODE node) # the test then fails, saying so
endif()
add_test(NAME test_view_browser
         COMMAND ${BV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/test_view_browser.mjs
                 $<TARGET_FILE:brickrender> ${CMAKE_CURRENT_BINARY_DIR}/view_browser.bv
                 ${CMAKE_CURRENT_BINARY_DIR}/view_browser)
add_test(NAME test_view_browser_store
         COMMAND sh -c "\"$1\" gen marschner-lobb --dims 64x64x64 --type u8 --steps 6 --brick 16 --quiet -o \"$2\""
                 sh $<TARGET_FILE:bricktool> ${CMAKE_CURRENT_BINARY_DIR}/view_browser.bv)
set_tests_properties(test_view_browser_store PROPERTIES FIXTURES_SETUP view_browser_store TIMEOUT 60)
set_tests_properties(test_view_browser PROPERTIES TIMEOUT 300 FIXTURES_REQUIRED view_browser_store
  ENVIRONMENT "${BV_MPI_ENV}")

# Across simulated nodes (tests/simnodes.sh: a network namespace, hostname
# and TCP link per node): the MPI tests, brickrender's pictures and faults.
# Skipped (exit 77), never passed, where namespaces cannot be made.
foreach(part mpi cli slices faults viewer slurm)
  add_test(NAME test_nodes_${part}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_nodes.sh ${part} ${PROJECT_BINARY_DIR})
  # Under the sanitizers (CI's second pass, several times slower) the node
  # layouts are 2 nodes of 1 rank and 2 nodes of 2 ranks (the cli part: 2
  # nodes of 2 ranks, which crosses the network and shares a node); the
  # Release pass runs all of them.
  # The pictures' runs give the watchdog 30 s: across simulated nodes on 2
  # cores some frames take seconds (bench/RESULTS.md); the faults part
  # checks the watchdog itself with its own limits.
  set(bv_nodes_env "${BV_MPI_ENV};MPIEXEC=${MPIEXEC_EXECUTABLE};NET_TIMEOUT=30")
  if(BV_ENABLE_ASAN)
    list(APPEND bv_nodes_env "NODES_CONFIGS=2,1 2,2" "CLI_CONFIGS=2,2")
  endif()
  set_tests_properties(test_nodes_${part} PROPERTIES TIMEOUT 400 PROCESSORS 2 SKIP_RETURN_CODE 77
    RESOURCE_LOCK simnodes ENVIRONMENT "${bv_nodes_env}")
endforeach()
