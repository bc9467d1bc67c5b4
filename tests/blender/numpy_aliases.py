# SPDX-License-Identifier: MIT
# Debian's Blender 3.4 glTF importer still uses the numpy aliases that numpy
# 1.24 removed (numpy.bool, numpy.int, ...). Importing this module before
# the importer runs restores them.
import numpy

for alias, value in (("bool", bool), ("int", int), ("float", float), ("complex", complex), ("object", object),
                     ("str", str)):
    if alias not in numpy.__dict__:
        setattr(numpy, alias, value)
