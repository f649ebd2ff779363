#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Rewrites a .cu file of src/cuda into C++ for the CPU emulation: kernel<<<grid, block, smem,
stream>>>(args) becomes emu::launch(grid, block, smem, [&] { kernel(args); }), and the dynamic
shared memory declaration becomes a pointer to the emulator's buffer."""
import re
import sys

src = open(sys.argv[1]).read()


def split_top(s):
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch in "([{<":
            depth += 1
        elif ch in ")]}>":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    parts.append(cur.strip())
    return parts


def launch(m):
    kernel, config, args = m.group(1), split_top(m.group(2)), m.group(3)
    while len(config) < 3:
        config.append("0")
    return "::emu::launch(unsigned({}), unsigned({}), size_t({}), [&] {{ {}({}); }});".format(
        config[0], config[1], config[2], kernel, args)


src, n = re.subn(r"(\w+)<<<(.+?)>>>\((.*?)\);", launch, src, flags=re.S)
src = re.sub(r"extern __shared__ (\w+) (\w+)\[\];",
             r"\1* \2 = static_cast<\1*>(::emu::dynamic_shared());", src)
sys.stdout.write('#line 1 "{}"\n'.format(sys.argv[1]) + src)
sys.stderr.write("{}: {} launches rewritten\n".format(sys.argv[1], n))
