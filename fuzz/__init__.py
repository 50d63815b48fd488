"""Coverage-guided (atheris/libFuzzer) harnesses for the parsers and the FC's handlers.

Each ``fuzz.fuzz_<target>`` module has ``TestOneInput(data: bytes)`` and ``main()``; run one
with ``python -m fuzz.fuzz_<target> [libFuzzer flags] [corpus dirs]`` (see fuzz/README.md).
The project's modules are instrumented for coverage only when a harness runs as a program,
so importing one from a test leaves the modules of the test session as they are.
"""
