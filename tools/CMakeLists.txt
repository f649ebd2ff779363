# SPDX-License-Identifier: Apache-2.0
# The command-line parser shared by the langsvr tool and the bench/ programs.
add_library(langsvr_cli_args STATIC common/cli_args.cpp)
target_link_libraries(langsvr_cli_args PUBLIC langsvr_core fmt::fmt)
target_include_directories(langsvr_cli_args PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
langsvr_set_warnings(langsvr_cli_args)

if(NOT LANGSVR_BUILD_TOOLS)
  return()
endif()
# The viewer page is compiled into the tool, so `langsvr serve` needs no files beside it.
set(LANGSVR_VIEWER_PAGE_SOURCE ${CMAKE_CURRENT_SOURCE_DIR}/langsvr/viewer/index.html)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${LANGSVR_VIEWER_PAGE_SOURCE})
file(READ ${LANGSVR_VIEWER_PAGE_SOURCE} LANGSVR_VIEWER_PAGE)
if(LANGSVR_VIEWER_PAGE MATCHES "\\)LSVRPAGE\"")
  message(FATAL_ERROR "langsvr: ${LANGSVR_VIEWER_PAGE_SOURCE} contains the raw-string delimiter )LSVRPAGE\"")
endif()
configure_file(langsvr/viewer/viewer_page.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/viewer_page.h @ONLY)

add_executable(langsvr_cli langsvr/main.cpp langsvr/demo.cpp langsvr/ovs_commands.cpp langsvr/doctor.cpp langsvr/serve.cpp)
set_target_properties(langsvr_cli PROPERTIES OUTPUT_NAME langsvr)
target_include_directories(langsvr_cli PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(langsvr_cli PRIVATE langsvr_core langsvr_cli_args fmt::fmt nlohmann_json::nlohmann_json langsvr_httplib)
langsvr_set_warnings(langsvr_cli)
install(TARGETS langsvr_cli RUNTIME DESTINATION bin)
