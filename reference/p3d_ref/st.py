"""The safetensors layout, read and written with numpy only (no `safetensors` package here).

[u64 LE header length N][N bytes JSON header][data]; header maps name -> {dtype, shape,
data_offsets} plus "__metadata__" (str -> str). Data starts 64-byte aligned (header padded with
spaces), offsets are contiguous in insertion order, so files are readable by the safetensors
library too."""
import json
import os
import struct

import numpy as np

_DT = {"F32": np.float32, "F16": np.float16, "I32": np.int32, "I64": np.int64}
_NP = {np.dtype(np.float32): "F32", np.dtype(np.float16): "F16", np.dtype(np.int32): "I32",
       np.dtype(np.int64): "I64"}


def save(path, tensors, metadata=None):
    """tensors: dict name -> numpy array or torch tensor (float32/float16/int32/int64; bool and
    float64 are converted to int64/float32). BF16 torch tensors are written as BF16."""
    header, blobs, off = {}, [], 0
    for name, t in tensors.items():
        dtype = None
        try:
            import torch
            if isinstance(t, torch.Tensor):
                t = t.detach().cpu().contiguous()
                if t.dtype == torch.bfloat16:
                    dtype, raw = "BF16", t.view(torch.int16).numpy().tobytes()
                else:
                    if t.dtype == torch.float64:
                        t = t.float()
                    if t.dtype == torch.bool:
                        t = t.long()
                    t = t.numpy()
        except ImportError:
            pass
        if dtype is None:
            a = np.ascontiguousarray(t)
            if a.dtype == np.float64:
                a = a.astype(np.float32)
            if a.dtype == np.bool_:
                a = a.astype(np.int64)
            if a.dtype not in _NP:
                raise ValueError(f"{name}: unsupported dtype {a.dtype}")
            dtype, raw, shape = _NP[a.dtype], a.astype(a.dtype.newbyteorder("<")).tobytes(), list(a.shape)
        else:
            shape = list(t.shape)
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [off, off + len(raw)]}
        blobs.append(raw)
        off += len(raw)
    if metadata:
        header["__metadata__"] = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in metadata.items()}
    hs = json.dumps(header, separators=(",", ":")).encode()
    hs += b" " * ((-(8 + len(hs))) % 64)
    write_atomic(path, [struct.pack("<Q", len(hs)), hs, *blobs])


def to_storage(tensors, dtype="F32", keep=()):
    """dtype "F16": float32 tensors stored as float16 (round to nearest even; the engine widens them
    to float32 at load), except the names in keep (geometry buffers the engine checks against the
    config). A value beyond the float16 range is an error, not an inf."""
    if dtype == "F32":
        return tensors
    if dtype != "F16":
        raise ValueError(f"storage dtype {dtype}: expected F32 or F16")
    import torch
    out = {}
    for k, v in tensors.items():
        if isinstance(v, torch.Tensor) and v.dtype == torch.float32 and k not in keep:
            big = float(v.abs().max()) if v.numel() else 0.0
            if not big <= 65504.0:
                raise ValueError(f"{k}: |value| {big:g} does not fit float16 storage")
            v = v.half()
        out[k] = v
    return out


def write_atomic(path, chunks):
    """Writes the byte strings `chunks` to `path` durably: a temporary file in the same folder,
    fsync'd, renamed over `path`, then the folder fsync'd. A reader (or the engine) sees the old
    file or the complete new one, never a prefix (docs/reliability.md "Durable outputs")."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp.{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            for c in chunks:
                f.write(c)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a folder
    finally:
        os.close(fd)


def load(path):
    """Returns (dict name -> numpy array, metadata dict). BF16 is widened to float32."""
    with open(path, "rb") as f:
        buf = f.read()
    (n,) = struct.unpack("<Q", buf[:8])
    header = json.loads(buf[8:8 + n])
    meta = header.pop("__metadata__", {})
    data = buf[8 + n:]
    out = {}
    for name, info in header.items():
        b, e = info["data_offsets"]
        if info["dtype"] == "BF16":
            u = np.frombuffer(data[b:e], dtype="<u2").astype(np.uint32) << 16
            a = u.view(np.float32)
        else:
            a = np.frombuffer(data[b:e], dtype=np.dtype(_DT[info["dtype"]]).newbyteorder("<"))
        out[name] = a.reshape(info["shape"]).copy()
    return out, meta
