# SPDX-License-Identifier: Apache-2.0
# The installed package from outside: install this build into a scratch prefix, then build and run
# the examples (find_package) and a pkg-config consumer against that prefix only.
include(GNUInstallDirs)  # CMAKE_INSTALL_LIBDIR, as cmake/LangsvrInstall.cmake uses it
add_test(NAME package COMMAND ${CMAKE_COMMAND}
  -DLANGSVR_SOURCE_DIR=${PROJECT_SOURCE_DIR}
  -DLANGSVR_BUILD_DIR=${PROJECT_BINARY_DIR}
  -DLANGSVR_VERSION=${PROJECT_VERSION}
  -DLANGSVR_LIBDIR=${CMAKE_INSTALL_LIBDIR}
  -DWORK_DIR=${CMAKE_BINARY_DIR}/package-test
  -DCONFIG=$<CONFIG>
  -DGENERATOR=${CMAKE_GENERATOR}
  -DC_COMPILER=${CMAKE_C_COMPILER}
  -DCXX_COMPILER=${CMAKE_CXX_COMPILER}
  -P ${CMAKE_CURRENT_SOURCE_DIR}/run_package_test.cmake)
set_tests_properties(package PROPERTIES TIMEOUT 300 ENVIRONMENT "LANGSVR_NUM_THREADS=2" RUN_SERIAL ON)
