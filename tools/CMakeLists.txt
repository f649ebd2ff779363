# SPDX-License-Identifier: Apache-2.0
add_executable(langsvr_cli langsvr/main.cpp langsvr/cli_args.cpp)
set_target_properties(langsvr_cli PROPERTIES OUTPUT_NAME langsvr)
target_link_libraries(langsvr_cli PRIVATE langsvr fmt::fmt)
target_include_directories(langsvr_cli PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/langsvr)
langsvr_set_warnings(langsvr_cli)
install(TARGETS langsvr_cli RUNTIME DESTINATION bin)
