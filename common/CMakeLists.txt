# The small pieces every library and program may use: errors, the command
# line's parsers, clocks and thread teams, MPI launch and agreement.
add_library(bv_common STATIC bv_error.c bv_parse.c bv_par.c bv_launch.c)
target_include_directories(bv_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
set_target_properties(bv_common PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_link_libraries(bv_common PUBLIC Threads::Threads m MPI::MPI_C PRIVATE bv_warnings)
