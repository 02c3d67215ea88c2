"""Per-message signature cost on this machine (docs/decisions/0142): Ed25519 sign and verify of a
STATE-sized payload with `cryptography`, the option the routed swarm's authenticity did not take.

    .venv/bin/python -m bench.diagnostics.signature_cost [--n 20000]
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> int:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--bytes", type=int, default=64)
    a = ap.parse_args()
    key = Ed25519PrivateKey.generate()
    pub, msg = key.public_key(), os.urandom(a.bytes)
    t = time.perf_counter()
    for _ in range(a.n):
        sig = key.sign(msg)
    sign_s = (time.perf_counter() - t) / a.n
    t = time.perf_counter()
    for _ in range(a.n):
        pub.verify(sig, msg)
    verify_s = (time.perf_counter() - t) / a.n
    print(f"ed25519 {a.bytes}-byte message: sign {sign_s * 1e6:.1f} us, verify {verify_s * 1e6:.1f} us "
          f"(load average {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
