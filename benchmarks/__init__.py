"""Benchmarks (issue 3, section 4): accuracy on MOT15 and tracker-only speed against peers.

Run with `python -m benchmarks.run --out DIR` (`make bench`). Peer trackers live in their own
virtual environment (benchmarks/setup_peers.sh) and run through benchmarks/peer_worker.py.
"""
