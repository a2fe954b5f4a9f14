"""Build of the compiled kernels; everything else about the package is in pyproject.toml.

The simulations' inner loop (gyro_nodes/core/_kernels.c) and the ``/diagnostics`` encoder
(msgs_util/_cdr.c, whose notes say why it is compiled) need a C compiler at install.
``-ffp-contract=off`` keeps the compiler from fusing a multiply and an add on its own (the
kernel fuses them explicitly, the same way on every machine), so that a seed gives the
same samples everywhere.
"""

from setuptools import Extension, setup

_WARNINGS = [
    '-Wall',
    '-Wextra',
    '-Wno-unused-parameter',
    '-Wno-missing-field-initializers',
    '-Wno-psabi',
]

setup(
    ext_modules=[
        Extension(
            'gyro_nodes.core._kernels',
            sources=['gyro_nodes/core/_kernels.c'],
            extra_compile_args=['-O3', '-ffp-contract=off', *_WARNINGS],
        ),
        Extension(
            'msgs_util._cdr',
            sources=['msgs_util/_cdr.c'],
            extra_compile_args=['-O2', *_WARNINGS],
        ),
    ],
)
