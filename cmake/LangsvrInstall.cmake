# SPDX-License-Identifier: Apache-2.0
# Install and export rules of the langsvr package (included at the end of the top-level CMakeLists.txt).
#
# What a consumer gets, and nothing more:
#   <prefix>/lib*/liblangsvr.so.X.Y.Z (+ the SONAME and dev links)  the C ABI, langsvr_* only
#   <prefix>/include/langsvr/langsvr.h, langsvr_format.h, langsvr.hpp, langsvr_version.h
#   <prefix>/lib*/cmake/langsvr/  langsvrConfig.cmake, -ConfigVersion, langsvrTargets*.cmake
#   <prefix>/lib*/pkgconfig/langsvr.pc
#
# The exported target langsvr::langsvr is a plain shared library with include/ as its interface.
# Its link dependencies (the static langsvr_core, and fmt) are PRIVATE, and CMake puts PRIVATE
# dependencies of a SHARED library into no link interface (only a STATIC library carries them, as
# $<LINK_ONLY:...>, which is where $<BUILD_INTERFACE:langsvr_core> would be needed; CMake 3.25 has
# no $<BUILD_LOCAL_INTERFACE:>). So langsvr_core is not exported and Eigen, fmt and OpenEXR are not
# searched for by consumers. One trace remains: a PRIVATE *shared* dependency (fmt::fmt) is named
# in IMPORTED_LINK_DEPENDENT_LIBRARIES, a -rpath-link hint that consumers without such a target
# skip. The check below fails the configure if the link interface ever gains an entry.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(LANGSVR_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/langsvr" CACHE STRING
    "Where langsvrConfig.cmake is installed, relative to the prefix")
mark_as_advanced(LANGSVR_INSTALL_CMAKEDIR)

get_target_property(_langsvr_interface langsvr INTERFACE_LINK_LIBRARIES)
if(_langsvr_interface)
  foreach(_dep IN LISTS _langsvr_interface)
    if(NOT _dep MATCHES "^\\$<BUILD_INTERFACE:")
      message(FATAL_ERROR "langsvr: the shared library's link interface names '${_dep}'; the exported target "
                          "must not depend on internal or C++ libraries (link them PRIVATE, or wrap them in "
                          "$<BUILD_INTERFACE:>)")
    endif()
  endforeach()
endif()

# ---- the library and the public headers ----------------------------------------------------------
install(TARGETS langsvr EXPORT langsvrTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT Runtime NAMELINK_COMPONENT Development
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT Development
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT Runtime)
# Only the C ABI headers and the header-only C++ wrapper: the C++ core headers are internal.
install(FILES
    ${PROJECT_SOURCE_DIR}/include/langsvr/langsvr.h
    ${PROJECT_SOURCE_DIR}/include/langsvr/langsvr_format.h
    ${PROJECT_SOURCE_DIR}/include/langsvr/langsvr.hpp
    ${PROJECT_BINARY_DIR}/include/langsvr/langsvr_version.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/langsvr COMPONENT Development)

# ---- CMake package: find_package(langsvr CONFIG) -> langsvr::langsvr --------------------------------
install(EXPORT langsvrTargets NAMESPACE langsvr:: DESTINATION ${LANGSVR_INSTALL_CMAKEDIR} COMPONENT Development)
# The build tree is usable as a package too (-Dlangsvr_DIR=<build>), with the same target name.
export(EXPORT langsvrTargets NAMESPACE langsvr:: FILE ${PROJECT_BINARY_DIR}/langsvrTargets.cmake)

# The same Config file twice: one for the install tree, one beside the build tree's export.
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/langsvrConfig.cmake.in
  ${PROJECT_BINARY_DIR}/package/langsvrConfig.cmake
  INSTALL_DESTINATION ${LANGSVR_INSTALL_CMAKEDIR})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/langsvrConfig.cmake.in
  ${PROJECT_BINARY_DIR}/langsvrConfig.cmake
  INSTALL_DESTINATION ${PROJECT_BINARY_DIR} INSTALL_PREFIX ${PROJECT_BINARY_DIR})
# Before 1.0 any minor release may break the ABI (the SONAME is 0.<minor>): only the same
# major.minor satisfies a request. After 1.0 this becomes SameMajorVersion.
write_basic_package_version_file(${PROJECT_BINARY_DIR}/langsvrConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/package/langsvrConfig.cmake ${PROJECT_BINARY_DIR}/langsvrConfigVersion.cmake
  DESTINATION ${LANGSVR_INSTALL_CMAKEDIR} COMPONENT Development)

# ---- pkg-config: langsvr.pc ---------------------------------------------------------------------
# Written at install time, so that its prefix is the one actually installed to (also with
# `cmake --install --prefix P`; DESTDIR staging keeps the final prefix, as it should).
set(_langsvr_pc_libdir "\${prefix}/${CMAKE_INSTALL_LIBDIR}")
set(_langsvr_pc_includedir "\${prefix}/${CMAKE_INSTALL_INCLUDEDIR}")
if(IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}")
  set(_langsvr_pc_libdir "${CMAKE_INSTALL_LIBDIR}")
endif()
if(IS_ABSOLUTE "${CMAKE_INSTALL_INCLUDEDIR}")
  set(_langsvr_pc_includedir "${CMAKE_INSTALL_INCLUDEDIR}")
endif()
install(CODE "
  set(PROJECT_VERSION \"${PROJECT_VERSION}\")
  set(LANGSVR_PC_PREFIX \"\${CMAKE_INSTALL_PREFIX}\")
  set(LANGSVR_PC_LIBDIR [=[${_langsvr_pc_libdir}]=])
  set(LANGSVR_PC_INCLUDEDIR [=[${_langsvr_pc_includedir}]=])
  configure_file(\"${PROJECT_SOURCE_DIR}/cmake/langsvr.pc.in\" \"${PROJECT_BINARY_DIR}/langsvr.pc\" @ONLY)
  " COMPONENT Development)
install(FILES ${PROJECT_BINARY_DIR}/langsvr.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig COMPONENT Development)
