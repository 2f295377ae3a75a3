# Shared compile settings for every drystone target.
add_library(drystone_warnings INTERFACE)
target_compile_options(drystone_warnings INTERFACE -Wall -Wextra -Wpedantic -Wno-unused-parameter)
if(DRYSTONE_SANITIZE)
  target_compile_options(drystone_warnings INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer
                                                     -fno-sanitize-recover=undefined)
  target_link_options(drystone_warnings INTERFACE -fsanitize=address,undefined)
endif()

# drystone_add_library(NAME folder_name SOURCES ... PUBLIC_DEPS ... PRIVATE_DEPS ...)
# Creates library drystone_<NAME> with alias drystone::<NAME>; public headers live in
# <folder>/include/drystone/<NAME>/.
function(drystone_add_library NAME)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(drystone_${NAME} ${ARG_SOURCES})
  add_library(drystone::${NAME} ALIAS drystone_${NAME})
  target_include_directories(drystone_${NAME} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(drystone_${NAME} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE drystone_warnings ${ARG_PRIVATE_DEPS})
endfunction()
