# SPDX-License-Identifier: Apache-2.0
# The examples are standalone projects that find the installed package (see README.md). Built
# from here (LANGSVR_BUILD_EXAMPLES) they use the in-tree langsvr::langsvr target instead, which
# LANGSVR_EXAMPLES_IN_TREE tells them; the programs are the same.
set(LANGSVR_EXAMPLES_IN_TREE ON)
add_subdirectory(c_query)
add_subdirectory(cpp_embed)
