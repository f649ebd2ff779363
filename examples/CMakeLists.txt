# SPDX-License-Identifier: Apache-2.0
# Examples link the installed package; they arrive with the C ABI (see README.md here).
