#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Convert CLIP weights into a langsvr CLIP text model file (docs/clip.md).

The output is a safetensors file holding only the text tower, under OpenCLIP's parameter names,
in float16 or float32, with __metadata__ naming the attention heads, the activation, the shape
and the BPE merge list, so that langsvr's native encoder (make_clip_text_encoder) needs nothing
else at run time. This script is for preparing that file once; langsvr never runs Python.

Inputs:
  - a .safetensors file, or a folder holding one, with OpenCLIP names (a whole CLIP model or its
    text tower, optionally under a "text." prefix) or Hugging Face CLIPModel /
    CLIPTextModelWithProjection names (text_model.*, text_projection.weight);
  - a PyTorch checkpoint (.pt, .pth, .bin; OpenAI's TorchScript archives too): needs torch;
  - --open-clip MODEL --pretrained TAG: builds the model with the open_clip package (downloads the
    weights into open_clip's cache) and reads heads, activation and merges from it.

Safetensors inputs need no third-party package (NumPy makes them faster when installed).

Examples:
  python3 scripts/convert_clip_weights.py --open-clip ViT-B-16 --pretrained laion2b_s34b_b88k --out clip-vit-b-16.safetensors
  python3 scripts/convert_clip_weights.py --input open_clip_pytorch_model.bin --activation gelu \\
      --merges bpe_simple_vocab_16e6.txt.gz --model ViT-B-16 --out clip-vit-b-16.safetensors
  python3 scripts/convert_clip_weights.py --input path/to/hf-clip-vit-base-patch16/ --out clip.safetensors
"""

import argparse
import gzip
import json
import os
import struct
import sys

try:
    import numpy as np
except ImportError:  # safetensors inputs still work, more slowly
    np = None

NUM_MERGES = 48894  # CLIP uses the first 48894 merges of its list (vocabulary 49408)
DTYPE_SIZES = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U8": 1, "BOOL": 1}
NUMPY_DTYPES = {"F64": "<f8", "F32": "<f4", "F16": "<f2"}


class ConvertError(Exception):
    pass


# ---- tensors: raw little-endian bytes with a dtype and a shape --------------------------------


class Tensor:
    def __init__(self, dtype, shape, data):
        self.dtype, self.shape, self.data = dtype, tuple(int(d) for d in shape), data
        count = 1
        for d in self.shape:
            count *= d
        if dtype not in DTYPE_SIZES or count * DTYPE_SIZES[dtype] != len(data):
            raise ConvertError("tensor of dtype %s and shape %s holds %d bytes" % (dtype, list(self.shape), len(data)))

    def count(self):
        return len(self.data) // DTYPE_SIZES[self.dtype]


def _floats(t):
    """The values of a float tensor as a NumPy float32 array, or a Python list without NumPy."""
    if t.dtype not in ("F64", "F32", "F16", "BF16"):
        raise ConvertError("tensor of dtype %s is not a float tensor" % t.dtype)
    if np is not None:
        if t.dtype == "BF16":
            return (np.frombuffer(t.data, "<u2").astype("<u4") << 16).view("<f4")
        return np.frombuffer(t.data, NUMPY_DTYPES[t.dtype]).astype("<f4")
    n = t.count()
    if t.dtype == "BF16":
        words = struct.unpack("<%dH" % n, t.data)
        return list(struct.unpack("<%df" % n, struct.pack("<%dI" % n, *[w << 16 for w in words])))
    return list(struct.unpack("<%d%s" % (n, {"F64": "d", "F32": "f", "F16": "e"}[t.dtype]), t.data))


def _pack(values, dtype):
    """float32 values (array or list) as F32 or F16 bytes (F16 rounds to nearest even)."""
    if np is not None:
        values = np.asarray(values, "<f4")
        if dtype == "F16":
            if np.isfinite(values).all() and not np.isfinite(values.astype("<f2")).all():
                raise ConvertError("a value does not fit float16; use --dtype fp32")
            return values.astype("<f2").tobytes()
        return values.tobytes()
    out = []
    for i in range(0, len(values), 1 << 20):  # chunks: a list of 25M floats would take GBs
        chunk = values[i : i + (1 << 20)]
        try:
            out.append(struct.pack("<%d%s" % (len(chunk), "e" if dtype == "F16" else "f"), *chunk))
        except OverflowError:
            raise ConvertError("a value does not fit float16; use --dtype fp32")
    return b"".join(out)


def convert_dtype(t, dtype):
    return t if t.dtype == dtype else Tensor(dtype, t.shape, _pack(_floats(t), dtype))


def transpose2d(t):
    rows, cols = t.shape
    size = DTYPE_SIZES[t.dtype]
    if np is not None:
        a = np.frombuffer(t.data, "<u%d" % size).reshape(rows, cols)
        return Tensor(t.dtype, (cols, rows), np.ascontiguousarray(a.T).tobytes())
    out = bytearray(len(t.data))
    for r in range(rows):
        for c in range(cols):
            src, dst = (r * cols + c) * size, (c * rows + r) * size
            out[dst : dst + size] = t.data[src : src + size]
    return Tensor(t.dtype, (cols, rows), bytes(out))


def concat0(tensors):
    dtype = tensors[0].dtype
    tensors = [convert_dtype(t, dtype) for t in tensors]
    return Tensor(dtype, (sum(t.shape[0] for t in tensors),) + tensors[0].shape[1:], b"".join(t.data for t in tensors))


# ---- safetensors -------------------------------------------------------------------------------


def read_safetensors(path):
    """name -> Tensor, and the metadata, of a safetensors file (checked as langsvr checks it)."""
    with open(path, "rb") as f:
        blob = f.read()
    if len(blob) < 8:
        raise ConvertError("%s: too short for a safetensors file" % path)
    (n,) = struct.unpack("<Q", blob[:8])
    if n > len(blob) - 8:
        raise ConvertError("%s: header length %d exceeds the file" % (path, n))
    try:
        header = json.loads(blob[8 : 8 + n].decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise ConvertError("%s: the header is not valid JSON: %s" % (path, e))
    data = memoryview(blob)[8 + n :]
    metadata = header.pop("__metadata__", {}) or {}
    tensors = {}
    for name, e in header.items():
        begin, end = e["data_offsets"]
        if not 0 <= begin <= end <= len(data):
            raise ConvertError("%s: tensor %r: data_offsets out of range" % (path, name))
        if e["dtype"] not in DTYPE_SIZES:
            continue  # a dtype the text tower never uses
        tensors[name] = Tensor(e["dtype"], e["shape"], bytes(data[begin:end]))
    return tensors, metadata


def write_safetensors(path, tensors, metadata):
    """Tensors in the given order; the header padded with spaces to a multiple of 8 bytes."""
    header, offset = {"__metadata__": metadata}, 0
    for name, t in tensors:
        header[name] = {"dtype": t.dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(t.data)]}
        offset += len(t.data)
    text = json.dumps(header, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for _, t in tensors:
            f.write(t.data)
    os.replace(tmp, path)


# ---- PyTorch checkpoints (torch only when such a file is given) ---------------------------------


def _torch():
    try:
        import torch
    except ImportError:
        raise ConvertError("reading a PyTorch checkpoint needs torch (pip install torch), or convert from a .safetensors file")
    if np is None:
        raise ConvertError("reading a PyTorch checkpoint needs NumPy (pip install numpy)")
    return torch


def tensors_from_state_dict(state):
    torch = _torch()
    out = {}
    for name, value in state.items():
        if not isinstance(value, torch.Tensor) or not value.is_floating_point():
            continue
        out[name] = Tensor("F32", tuple(value.shape), value.detach().to(torch.float32).contiguous().cpu().numpy().astype("<f4").tobytes())
    return out


def read_torch_checkpoint(path):
    torch = _torch()
    try:
        state = torch.jit.load(path, map_location="cpu").state_dict()  # OpenAI's TorchScript archives
        jit = True
    except Exception:
        state = torch.load(path, map_location="cpu", weights_only=False)
        jit = False
    for key in ("state_dict", "model", "module"):
        if isinstance(state, dict) and key in state and isinstance(state[key], dict):
            state = state[key]
    if not isinstance(state, dict):
        raise ConvertError("%s: not a state dict" % path)
    state = {k[len("module.") :] if k.startswith("module.") else k: v for k, v in state.items()}
    return tensors_from_state_dict(state), jit


# ---- the text tower under OpenCLIP's names ---------------------------------------------------------


def text_tower(tensors):
    """OpenCLIP text tower tensors from OpenCLIP or Hugging Face names; the layout's name."""
    for prefix in ("", "text."):
        if prefix + "token_embedding.weight" in tensors:
            keep = ("token_embedding.weight", "positional_embedding", "transformer.resblocks.", "ln_final.", "text_projection")
            out = {}
            for name, t in tensors.items():
                if name.startswith(prefix) and name[len(prefix) :].startswith(keep):
                    out[name[len(prefix) :]] = t
            return out, "open_clip"
    if "text_model.embeddings.token_embedding.weight" in tensors:
        return _from_hugging_face(tensors), "hugging_face"
    raise ConvertError("no CLIP text tower: neither token_embedding.weight (OpenCLIP) nor text_model.embeddings.token_embedding.weight (Hugging Face)")


def _need(tensors, name):
    if name not in tensors:
        raise ConvertError("missing tensor %r" % name)
    return tensors[name]


def _from_hugging_face(t):
    out = {
        "token_embedding.weight": _need(t, "text_model.embeddings.token_embedding.weight"),
        "positional_embedding": _need(t, "text_model.embeddings.position_embedding.weight"),
        "ln_final.weight": _need(t, "text_model.final_layer_norm.weight"),
        "ln_final.bias": _need(t, "text_model.final_layer_norm.bias"),
        "text_projection": transpose2d(_need(t, "text_projection.weight")),  # nn.Linear [D, W] -> [W, D]
    }
    i = 0
    while "text_model.encoder.layers.%d.layer_norm1.weight" % i in t:
        h, o = "text_model.encoder.layers.%d." % i, "transformer.resblocks.%d." % i
        out[o + "attn.in_proj_weight"] = concat0([_need(t, h + "self_attn.%s_proj.weight" % p) for p in "qkv"])
        out[o + "attn.in_proj_bias"] = concat0([_need(t, h + "self_attn.%s_proj.bias" % p) for p in "qkv"])
        for a, b in (("attn.out_proj", "self_attn.out_proj"), ("ln_1", "layer_norm1"), ("ln_2", "layer_norm2"), ("mlp.c_fc", "mlp.fc1"), ("mlp.c_proj", "mlp.fc2")):
            out[o + a + ".weight"] = _need(t, h + b + ".weight")
            out[o + a + ".bias"] = _need(t, h + b + ".bias")
        i += 1
    return out


def tower_shape(t):
    vocab, width = _need(t, "token_embedding.weight").shape
    layers = 0
    while "transformer.resblocks.%d.ln_1.weight" % layers in t:
        layers += 1
    if layers == 0:
        raise ConvertError("no transformer.resblocks.0.*")
    return {
        "width": width,
        "layers": layers,
        "vocab_size": vocab,
        "context_length": _need(t, "positional_embedding").shape[0],
        "mlp_width": _need(t, "transformer.resblocks.0.mlp.c_fc.weight").shape[0],
        "output_dim": _need(t, "text_projection").shape[1],
    }


# ---- merges ----------------------------------------------------------------------------------------


def merges_text(path):
    """The version line and the first NUM_MERGES merges of a merge list (.gz or plain text)."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:2] == b"\x1f\x8b":
        raw = gzip.decompress(raw)
    lines = raw.decode("utf-8").split("\n")
    merges = lines[1 : NUM_MERGES + 1]
    if len(merges) < NUM_MERGES or any(len(m.split()) != 2 for m in merges):
        raise ConvertError("%s: not a CLIP merge list (needs %d lines of two symbols after the header)" % (path, NUM_MERGES))
    return "\n".join([lines[0]] + merges) + "\n"


# ---- the command line ----------------------------------------------------------------------------


def find_in_folder(folder):
    for name in ("open_clip_model.safetensors", "model.safetensors", "open_clip_pytorch_model.bin", "pytorch_model.bin"):
        if os.path.isfile(os.path.join(folder, name)):
            return os.path.join(folder, name)
    raise ConvertError("%s: no model.safetensors, open_clip_model.safetensors, pytorch_model.bin or open_clip_pytorch_model.bin" % folder)


def folder_hints(folder):
    """Heads, activation and merges from the config files that come with HF / open_clip hub models."""
    hints = {}
    hf = os.path.join(folder, "config.json")
    if os.path.isfile(hf):
        cfg = json.load(open(hf))
        text = cfg.get("text_config", cfg)
        if "num_attention_heads" in text:
            hints["heads"] = int(text["num_attention_heads"])
        if text.get("hidden_act") in ("gelu", "quick_gelu"):
            hints["activation"] = text["hidden_act"]
    oc = os.path.join(folder, "open_clip_config.json")
    if os.path.isfile(oc):
        cfg = json.load(open(oc)).get("model_cfg", {})
        if "heads" in cfg.get("text_cfg", {}):
            hints["heads"] = int(cfg["text_cfg"]["heads"])
        hints["activation"] = "quick_gelu" if cfg.get("quick_gelu") else "gelu"
    for name in ("merges.txt", "bpe_simple_vocab_16e6.txt.gz"):
        if os.path.isfile(os.path.join(folder, name)):
            hints["merges"] = os.path.join(folder, name)
    return hints


def from_open_clip(model_name, pretrained):
    try:
        import open_clip
    except ImportError:
        raise ConvertError("--open-clip needs the open_clip package (pip install open_clip_torch)")
    model = open_clip.create_model(model_name, pretrained=pretrained, device="cpu")
    text = getattr(model, "text", model)  # CustomTextCLIP keeps its tower under .text
    block = text.transformer.resblocks[0]
    hints = {
        "heads": int(block.attn.num_heads),
        "activation": "quick_gelu" if type(block.mlp.gelu).__name__ == "QuickGELU" else "gelu",
        "merges": open_clip.tokenizer.default_bpe(),
    }
    return tensors_from_state_dict(model.state_dict()), hints


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--input", help="a .safetensors or PyTorch checkpoint, or a folder holding one")
    src.add_argument("--open-clip", metavar="MODEL", help="an open_clip model name, e.g. ViT-B-16 (with --pretrained)")
    p.add_argument("--pretrained", default="", help="open_clip pretrained tag, e.g. laion2b_s34b_b88k (recorded in the metadata)")
    p.add_argument("--out", required=True, help="the langsvr CLIP text model file to write (.safetensors)")
    p.add_argument("--dtype", choices=("fp16", "fp32"), default="fp16", help="stored weight type (default fp16: half the size)")
    p.add_argument("--merges", help="CLIP's merge list (bpe_simple_vocab_16e6.txt.gz, or HF's merges.txt)")
    p.add_argument("--heads", type=int, help="attention heads (default: from the checkpoint's config, else width / 64)")
    p.add_argument("--activation", choices=("gelu", "quick_gelu"), help="MLP activation (required when the checkpoint does not say)")
    p.add_argument("--model", default="", help="model name for the metadata, e.g. ViT-B-16")
    args = p.parse_args(argv)

    try:
        hints, source = {}, ""
        if args.open_clip:
            if not args.pretrained:
                raise ConvertError("--open-clip needs --pretrained")
            tensors, hints = from_open_clip(args.open_clip, args.pretrained)
            source = "open_clip %s %s" % (args.open_clip, args.pretrained)
        else:
            path = args.input
            if os.path.isdir(path):
                hints = folder_hints(path)
                path = find_in_folder(path)
            if not os.path.isfile(path):
                raise ConvertError("%s: no such file" % path)
            if path.endswith(".safetensors"):
                tensors, meta = read_safetensors(path)
                for key in ("heads", "activation"):
                    if key in meta:
                        hints[key] = int(meta[key]) if key == "heads" else meta[key]
            else:
                tensors, jit = read_torch_checkpoint(path)
                if jit:
                    hints.setdefault("activation", "quick_gelu")  # OpenAI's original models
            source = os.path.basename(path)
        tower, layout = text_tower(tensors)
        shape = tower_shape(tower)
        heads = args.heads or hints.get("heads")
        if not heads:  # OpenCLIP's rule for its text towers: 64 channels per head
            if shape["width"] % 64:
                raise ConvertError("the checkpoint does not say how many attention heads it has and width %d is not a multiple of 64: pass --heads" % shape["width"])
            heads = shape["width"] // 64
        if heads <= 0 or shape["width"] % heads:
            raise ConvertError("width %d is not divisible by %d heads" % (shape["width"], heads))
        activation = args.activation or hints.get("activation")
        if not activation:
            raise ConvertError("the checkpoint does not say which activation its MLP uses: pass --activation gelu (OpenCLIP's LAION-trained models) or quick_gelu (OpenAI's)")
        merges = args.merges or hints.get("merges")
        if not merges:
            raise ConvertError("pass --merges bpe_simple_vocab_16e6.txt.gz (it comes with open_clip and OpenAI CLIP) so that the model file carries its tokenizer")
        metadata = {
            "format": "pt",
            "langsvr_format": "clip_text",
            "langsvr_format_version": "1",
            "model": args.model or (args.open_clip or ""),
            "pretrained": args.pretrained,
            "source": source,
            "source_layout": layout,
            "heads": str(heads),
            "activation": activation,
            "bpe_merges": merges_text(merges),
        }
        metadata.update({k: str(v) for k, v in shape.items()})
        dtype = "F16" if args.dtype == "fp16" else "F32"
        order = ["token_embedding.weight", "positional_embedding"]
        for i in range(shape["layers"]):
            b = "transformer.resblocks.%d." % i
            order += [b + n for n in ("ln_1.weight", "ln_1.bias", "attn.in_proj_weight", "attn.in_proj_bias", "attn.out_proj.weight", "attn.out_proj.bias",
                                      "ln_2.weight", "ln_2.bias", "mlp.c_fc.weight", "mlp.c_fc.bias", "mlp.c_proj.weight", "mlp.c_proj.bias")]
        order += ["ln_final.weight", "ln_final.bias", "text_projection"]
        write_safetensors(args.out, [(n, convert_dtype(_need(tower, n), dtype)) for n in order], metadata)
        print("wrote %s: %s text tower (width %d, %d layers, %d heads, %s, output %d), %s, from %s" %
              (args.out, layout, shape["width"], shape["layers"], heads, activation, shape["output_dim"], args.dtype, source))
        return 0
    except (ConvertError, OSError, KeyError, ValueError) as e:
        print("convert_clip_weights: error: %s" % e, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
