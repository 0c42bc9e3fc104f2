# The readers of users' formats (bv_source.h), each with the library made for
# it: teem (NRRD), niftilib (NIfTI-1/2), libtiff, libhdf5; MRC headers are read
# here (the CCP4 library crashed on fuzzed maps);
# zlib and libbz2 for NRRD's compressed data.
find_library(BV_TEEM_LIB teem PATHS /usr/lib REQUIRED)
find_library(BV_NIFTI2_LIB nifti2 REQUIRED)
find_library(BV_ZNZ_LIB znz REQUIRED)
find_library(BV_BZ2_LIB bz2 REQUIRED)
pkg_check_modules(TIFF REQUIRED IMPORTED_TARGET libtiff-4)
pkg_check_modules(HDF5 REQUIRED IMPORTED_TARGET hdf5)
pkg_check_modules(ZLIB REQUIRED IMPORTED_TARGET zlib)

add_library(bv_formats STATIC raw/bv_raw.c gen/bv_gen.c image/bv_image.c source/bv_source_name.c)
set_target_properties(bv_formats PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(bv_formats PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/raw ${CMAKE_CURRENT_SOURCE_DIR}/gen ${CMAKE_CURRENT_SOURCE_DIR}/image
  ${CMAKE_CURRENT_SOURCE_DIR}/source)
target_link_libraries(bv_formats PUBLIC bv_store PRIVATE bv_warnings PkgConfig::PNG m)

# The importers, a shared library that bricktool loads on the first input
# that is neither raw nor a brick file: linking teem, libhdf5, libtiff,
# and niftilib into bricktool would cost every run of it some 20 ms
# of loading 50 more libraries before main.
# GDCM (Debian's libgdcm-dev) reads DICOM: headers, every transfer syntax it
# decodes, series scanning.
find_package(GDCM REQUIRED)
add_library(bv_import SHARED
  source/bv_source.c nrrd/bv_nrrd.c nifti/bv_nifti.c tiff/bv_tiff.c hdf5/bv_hdf5.c mrc/bv_mrc.c
  zarr/bv_zarr.c dicom/bv_dicom.cc)
target_include_directories(bv_import PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/source)
target_include_directories(bv_import SYSTEM PRIVATE /usr/include/nifti)
target_link_libraries(bv_import PUBLIC bv_formats bv_store PRIVATE bv_warnings
  ${BV_TEEM_LIB} ${BV_NIFTI2_LIB} ${BV_ZNZ_LIB} ${BV_BZ2_LIB} PkgConfig::TIFF PkgConfig::HDF5
  PkgConfig::ZLIB PkgConfig::CJSON PkgConfig::ZSTD PkgConfig::BLOSC gdcmMSFF m)
target_include_directories(bv_import SYSTEM PRIVATE ${GDCM_INCLUDE_DIRS})
target_link_options(bv_import PRIVATE -Wl,--exclude-libs,ALL)

if(BV_WITH_OPENVDB)
  # A shared library that bricktool loads only for .vdb input: linking
  # OpenVDB and its dependencies into bricktool costs every run of it tens of
  # milliseconds of symbol binding before main.
  add_library(bv_vdb SHARED vdb/bv_vdb.cc vdb/bv_vdb_slices.c)
  target_include_directories(bv_vdb PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/vdb)
  target_link_libraries(bv_vdb PUBLIC bv_store PRIVATE bv_warnings OpenVDB::openvdb)
  # The copy of bv_store inside stays private to the library.
  target_link_options(bv_vdb PRIVATE -Wl,--exclude-libs,ALL)
  target_compile_definitions(bv_vdb PUBLIC BV_HAVE_OPENVDB)
endif()
