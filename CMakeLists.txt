cmake_minimum_required(VERSION 3.20)
project(brickvol VERSION 0.1.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(BV_BUILD_TESTS "Build the cmocka test suite" ON)
option(BV_BUILD_BENCH "Build the benchmark programs" ON)
option(BV_WERROR "Treat warnings as errors" OFF)
option(BV_ENABLE_ASAN "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(BV_WITH_ZSTD "Compile the zstd codec" ON)
option(BV_WITH_BLOSC "Compile the c-blosc codecs" ON)

find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(MPI REQUIRED COMPONENTS C)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
pkg_check_modules(CJSON REQUIRED IMPORTED_TARGET libcjson)
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET libpng)
if(BV_WITH_ZSTD)
  pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
endif()
if(BV_WITH_BLOSC)
  pkg_check_modules(BLOSC REQUIRED IMPORTED_TARGET blosc)
endif()

# Warnings and sanitizers for every target of the project (not dependencies).
add_library(bv_warnings INTERFACE)
target_compile_definitions(bv_warnings INTERFACE _POSIX_C_SOURCE=200809L)
target_compile_options(bv_warnings INTERFACE
  -Wall -Wextra -Wshadow -Wpointer-arith -Wstrict-prototypes -Wmissing-prototypes
  -Wformat=2 -Wvla $<$<BOOL:${BV_WERROR}>:-Werror>)
if(BV_ENABLE_ASAN)
  target_compile_options(bv_warnings INTERFACE
    -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  target_link_options(bv_warnings INTERFACE -fsanitize=address,undefined)
endif()

add_subdirectory(store)
add_subdirectory(formats)
add_subdirectory(render)
add_subdirectory(bricktool)

if(BV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(BV_BUILD_BENCH)
  add_subdirectory(bench)
endif()
