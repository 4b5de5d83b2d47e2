#!/usr/bin/env python3
"""Read an ALC session recording with scipy alone, without any of this project's code.

Usage: read_recording.py DIR [SAMPLE_VARIABLE ...]

Prints one JSON object: the number of blocks and samples, the variables and their units, the
SHA-256 of the chosen variables of samples.nc (default: all but wall_time_s; a per-sample
variable is a float32 row per block, flattened in block order) as big-endian float64 bytes,
variable after variable, and the number and SHA-256 of the commands in events.nc (the variables kind,
command_id, levitate_on, freq_rad_s, amplitude_n, phase_deg, static_n and seed of every event
whose kind code is below 20, variable after variable). The test suite compares these with the
same hashes computed in Rust from the blocks and commands that passed through the recorder.

Exit status 77 when scipy is missing (the test then skips).
"""

import hashlib
import json
import os
import sys

try:
    import numpy as np
    from scipy.io import netcdf_file
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"read_recording.py: scipy is missing ({e}); install it with 'pip install scipy'",
          file=sys.stderr)
    sys.exit(77)

COMMAND_VARS = ["kind", "command_id", "levitate_on", "freq_rad_s", "amplitude_n", "phase_deg",
                "static_n", "seed"]


def text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def main():
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    rec = sys.argv[1]
    out = {}
    # mmap=False: copy the data, so the file can be closed at once.
    with netcdf_file(os.path.join(rec, "samples.nc"), "r", mmap=False) as f:
        names = sys.argv[2:] or [n for n in f.variables if n != "wall_time_s"]
        out["blocks"] = int(f.variables["first_sample_index"].shape[0])
        out["samples"] = out["blocks"] * int(f.block_len)
        out["sample_rate_hz"] = float(f.sample_rate_hz)
        out["plant_name"] = text(f.plant_name)
        out["units"] = {n: text(v.units) for n, v in f.variables.items()}
        h = hashlib.sha256()
        for n in names:
            h.update(np.asarray(f.variables[n][:], dtype=">f8").ravel().tobytes())
        out["samples_sha256"] = h.hexdigest()
        out["hashed"] = names
    with netcdf_file(os.path.join(rec, "events.nc"), "r", mmap=False) as f:
        kind = np.asarray(f.variables["kind"][:], dtype=">f8")
        commands = kind < 20
        out["commands"] = int(commands.sum())
        out["acks"] = int((kind == 20).sum())
        out["kind_codes"] = text(f.kind_codes)
        h = hashlib.sha256()
        for n in COMMAND_VARS:
            h.update(np.asarray(f.variables[n][:], dtype=">f8")[commands].tobytes())
        out["commands_sha256"] = h.hexdigest()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
