# SPDX-License-Identifier: Apache-2.0
# The command-line parser shared by the langsvr tool and the bench/ programs.
add_library(langsvr_cli_args STATIC common/cli_args.cpp)
target_link_libraries(langsvr_cli_args PUBLIC langsvr_core fmt::fmt)
target_include_directories(langsvr_cli_args PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
langsvr_set_warnings(langsvr_cli_args)

if(NOT LANGSVR_BUILD_TOOLS)
  return()
endif()
add_executable(langsvr_cli langsvr/main.cpp langsvr/demo.cpp langsvr/ovs_commands.cpp langsvr/doctor.cpp)
set_target_properties(langsvr_cli PROPERTIES OUTPUT_NAME langsvr)
target_link_libraries(langsvr_cli PRIVATE langsvr_core langsvr_cli_args fmt::fmt nlohmann_json::nlohmann_json)
langsvr_set_warnings(langsvr_cli)
install(TARGETS langsvr_cli RUNTIME DESTINATION bin)
