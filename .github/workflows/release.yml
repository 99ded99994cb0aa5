# Wheels for every platform a theatre has, on a tag: one abi3 wheel per platform (Python 3.11
# and later), each installed and smoke-tested on a runner of its own, and the sdist.
# Actions are pinned to commits (their tags in the comments). .ci/run checks this file
# against the GitHub workflow schema.
name: release

on:
  push:
    tags: ["v*"]
  workflow_dispatch:

permissions:
  contents: read

jobs:
  wheels:
    name: wheel ${{ matrix.platform }}
    runs-on: ${{ matrix.runner }}
    strategy:
      fail-fast: false
      matrix:
        include:
          - { platform: linux-x86_64, runner: ubuntu-24.04, target: x86_64, manylinux: "2014" }
          - { platform: linux-aarch64, runner: ubuntu-24.04-arm, target: aarch64, manylinux: "2014" }
          - { platform: macos-x86_64, runner: macos-13, target: x86_64, manylinux: "off" }
          - { platform: macos-arm64, runner: macos-14, target: aarch64, manylinux: "off" }
          - { platform: windows-x64, runner: windows-2022, target: x64, manylinux: "off" }
    steps:
      - uses: actions/checkout@3d3c42e5aac5ba805825da76410c181273ba90b1 # v7.0.1
      - uses: actions/setup-python@5fda3b95a4ea91299a34e894583c3862153e4b97 # v7.0.0
        with:
          python-version: "3.11"
      - name: build
        uses: PyO3/maturin-action@e83996d129638aa358a18fbd1dfb82f0b0fb5d3b # v1.51.0
        with:
          target: ${{ matrix.target }}
          manylinux: ${{ matrix.manylinux }}
          args: --release --out dist
      - name: smoke test on this runner
        shell: bash
        run: |
          python -m venv smoke
          if [ -d smoke/Scripts ]; then bin=smoke/Scripts; else bin=smoke/bin; fi
          "$bin/python" -m pip install --find-links dist duet
          "$bin/duet" --version
          "$bin/duet" demo --seconds 5 --frontend none -q
          "$bin/duet" doctor --seconds 0.2 || true  # printed for the log; no display here
      - uses: actions/upload-artifact@bbbca2ddaa5d8feaa63e36b76fdaad77386f024f # v7.0.0
        with:
          name: wheel-${{ matrix.platform }}
          path: dist/*.whl

  sdist:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@3d3c42e5aac5ba805825da76410c181273ba90b1 # v7.0.1
      - name: build
        uses: PyO3/maturin-action@e83996d129638aa358a18fbd1dfb82f0b0fb5d3b # v1.51.0
        with:
          command: sdist
          args: --out dist
      - uses: actions/upload-artifact@bbbca2ddaa5d8feaa63e36b76fdaad77386f024f # v7.0.0
        with:
          name: sdist
          path: dist/*.tar.gz

  collect:
    needs: [wheels, sdist]
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/download-artifact@3e5f45b2cfb9172054b4087a40e8e0b5a5461e7c # v8.0.1
        with:
          path: dist
          merge-multiple: true
      - name: list
        run: ls -l dist
      - uses: actions/upload-artifact@bbbca2ddaa5d8feaa63e36b76fdaad77386f024f # v7.0.0
        with:
          name: release
          path: dist/*
