# SPDX-License-Identifier: MIT
"""Tests of the Python module `skinffd` (bindings/python), run by ctest as
Python.Bindings with Debian's python3 and numpy:

  PYTHONPATH=build/bindings/python SKINFFD_CLI=build/fitter/cli/skinffd \
  SKINFFD_SHARED_DATA=../shared/data python3 -m unittest -v test_bindings

Independent answers: `skinffd eval` (the command line) for the evaluated
meshes, numpy's own RMSE against the example meshes for the fit report, and
quaternions built by hand for the quaternion entry."""
import math
import os
import subprocess
import tempfile
import unittest

import numpy as np

import skinffd

DATA = os.environ["SKINFFD_SHARED_DATA"]
CLI = os.environ["SKINFFD_CLI"]
TWIST_ARM = os.path.join(DATA, "twist-arm", "examples.json")
ANGLES = [0, 15, 50, 85, 100]  # the twist-arm's examples: degrees about the forearm's y


def read_obj(path):
    with open(path) as f:
        return np.array([[float(x) for x in line.split()[1:4]] for line in f if line.startswith("v ")])


class TwistArm(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.rig_path = os.path.join(cls.tmp.name, "arm.rig")
        cls.report = skinffd.fit(TWIST_ARM, cls.rig_path, ffd_model="table", lattice="1x3x1",
                                 lattice_basis="bspline", ffd_smoothness=0, refine=0)
        cls.rig = skinffd.Rig(cls.rig_path)
        subprocess.run([CLI, "eval", cls.rig_path, "--examples", TWIST_ARM, "--out-dir",
                        os.path.join(cls.tmp.name, "eval")], check=True, capture_output=True)

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def euler_poses(self):
        forearm = self.rig.joint_names.index("forearm")
        euler = np.zeros((len(ANGLES), self.rig.joint_count, 3), dtype=np.float32)
        euler[:, forearm, 1] = np.radians(ANGLES)
        return euler

    def test_rig_describes_the_fit(self):
        self.assertEqual(self.rig.vertex_count, 2440)
        self.assertEqual(self.rig.joint_names, ["upperarm", "forearm", "hand"])
        self.assertEqual(self.rig.parents, [-1, 0, 1])
        self.assertEqual(len(self.rig.drivers), 1)
        driver = self.rig.drivers[0]
        self.assertEqual((driver["joint"], driver["coordinate"], driver["model"]), (1, "y", "table"))
        np.testing.assert_allclose(driver["keys"], np.radians(ANGLES), rtol=1e-6)
        self.assertEqual(self.rig.report["chosen_stage"], self.report["chosen_stage"])
        self.assertEqual(self.rig.rest_positions.shape, (2440, 3))
        self.assertGreater(self.rig.triangles.shape[0], 0)

    def test_a_batch_gives_the_command_lines_meshes(self):
        positions = self.rig.evaluate(self.euler_poses())
        self.assertEqual(positions.shape, (len(ANGLES), 2440, 3))
        self.assertEqual(positions.dtype, np.float32)
        for i, angle in enumerate(ANGLES):
            reference = read_obj(os.path.join(self.tmp.name, "eval", "twist_%03d.obj" % angle))
            diagonal = np.linalg.norm(reference.max(0) - reference.min(0))
            worst = np.linalg.norm(positions[i] - reference, axis=1).max()
            self.assertLess(worst, 1e-6 * diagonal, "pose %d degrees" % angle)

    def test_half_deltas_stay_within_their_bound(self):
        # Each delta within 2^-11 of its float; twist-arm's corrections are
        # below 0.1 units, two table entries a vertex: 2^-11 x 0.1 x 2 = 1e-4.
        half = skinffd.Rig(self.rig_path, half_deltas=True)
        self.assertTrue(half.half_deltas)
        self.assertFalse(self.rig.half_deltas)
        positions = half.evaluate(self.euler_poses())
        worst = 0.0
        for i, angle in enumerate(ANGLES):
            reference = read_obj(os.path.join(self.tmp.name, "eval", "twist_%03d.obj" % angle))
            worst = max(worst, np.abs(positions[i] - reference).max())
        self.assertLess(worst, 1e-4)
        # The halves are really used: some vertex differs from the float rig's.
        self.assertGreater(np.abs(positions - self.rig.evaluate(self.euler_poses())).max(), 0)

    def test_the_report_rmse_is_numpys(self):
        positions = self.rig.evaluate(self.euler_poses()).astype(np.float64)
        targets = np.stack([read_obj(os.path.join(DATA, "twist-arm", "twist_%03d.obj" % a)) for a in ANGLES])
        rmse = math.sqrt(np.mean(np.sum((positions - targets) ** 2, axis=2)))
        chosen = [s for s in self.report["stages"] if s["name"] == self.report["chosen_stage"]][0]
        self.assertAlmostEqual(rmse, chosen["example_rmse"], delta=1e-5 * chosen["example_rmse"])

    def test_quaternions_give_the_euler_shape(self):
        # R = R_rest * Ry(angle), by hand: q_rel = (0, sin(a/2), 0, cos(a/2)).
        euler = self.euler_poses()
        forearm = self.rig.joint_names.index("forearm")
        rest = self.rig.rest_rotations.astype(np.float64)
        rotations = np.tile(rest, (len(ANGLES), 1, 1))
        for i, angle in enumerate(np.radians(ANGLES)):
            x, y, z, w = rest[forearm]
            s, c = math.sin(angle / 2), math.cos(angle / 2)
            rotations[i, forearm] = [x * c - z * s, y * c + w * s, z * c + x * s, w * c - y * s]
        a, na = self.rig.evaluate(euler, normals=True)
        b, nb = self.rig.evaluate_quaternion(rotations, normals=True)
        np.testing.assert_allclose(b, a, atol=2e-5)
        np.testing.assert_allclose(nb, na, atol=2e-4)

    def test_batch_dimensions_are_kept(self):
        euler = self.euler_poses()[1:5].reshape(2, 2, self.rig.joint_count, 3)
        positions = self.rig.evaluate(euler)
        self.assertEqual(positions.shape, (2, 2, 2440, 3))
        np.testing.assert_array_equal(positions[1, 0], self.rig.evaluate(euler[1, 0]))
        # Translations replace the rest ones: the rest translations give the
        # same mesh, and the root moved by 0.5 along x moves every vertex so.
        translations = np.broadcast_to(self.rig.rest_translations, euler.shape).copy()
        np.testing.assert_allclose(self.rig.evaluate(euler, translations=translations), positions, atol=1e-6)
        translations[..., 0, 0] += 0.5
        moved = self.rig.evaluate(euler, translations=translations)
        np.testing.assert_allclose(moved - positions, np.broadcast_to([0.5, 0, 0], positions.shape), atol=1e-5)

    def test_errors_are_exceptions_with_the_reason(self):
        with self.assertRaisesRegex(FileNotFoundError, "/nonexistent/arm.rig: no such file"):
            skinffd.Rig("/nonexistent/arm.rig")
        with self.assertRaisesRegex(ValueError, r"euler has shape \(2, 3\); it must be \(\.\.\., 3, 3\)"):
            self.rig.evaluate(np.zeros((2, 3)))
        with self.assertRaisesRegex(ValueError, "quaternions: use evaluate_quaternion"):
            self.rig.evaluate(np.zeros((3, 4)))
        with self.assertRaisesRegex(ValueError, r"pose \[1\]: pose holds a NaN"):
            euler = self.euler_poses()
            euler[1, 0, 0] = np.nan
            self.rig.evaluate(euler)
        with self.assertRaisesRegex(ValueError, r"pose \[1, 2\]: pose holds a NaN"):  # the batch's own index
            euler = np.zeros((2, 3, self.rig.joint_count, 3), np.float32)
            euler[1, 2, 0, 0] = np.inf
            self.rig.evaluate(euler)
        # A float32 copy that cannot be made is numpy's MemoryError (it had
        # been a null array, and a crash).
        with self.assertRaises(MemoryError):
            self.rig.evaluate(np.broadcast_to(np.zeros((self.rig.joint_count, 3)), (2 ** 40, self.rig.joint_count, 3)))
        with self.assertRaisesRegex(ValueError, "did you mean --lattice"):
            skinffd.fit(TWIST_ARM, os.path.join(self.tmp.name, "x.rig"), latice="1x3x1")
        with open(TWIST_ARM, "rb") as f:
            manifest = f.read()
        with self.assertRaisesRegex(RuntimeError, "examples.json: is an input of this command"):
            skinffd.fit(TWIST_ARM, TWIST_ARM, refine=0)
        with open(TWIST_ARM, "rb") as f:
            self.assertEqual(f.read(), manifest)
        out = os.path.join(self.tmp.name, "x.rig")
        for value, said in ((-1, r"threads=-1: not in \[0, 1024\]"), (2.5, "threads=2.5: not an integer"),
                            ("4", "threads='4': not an integer"), (True, "threads=True: not an integer")):
            with self.assertRaisesRegex(ValueError, said):
                skinffd.fit(TWIST_ARM, out, threads=value)
        with self.assertRaisesRegex(ValueError, "force='yes': not True or False"):
            skinffd.fit(TWIST_ARM, out, force="yes")
        with self.assertRaisesRegex(ValueError, "lattice=None: give a value"):
            skinffd.fit(TWIST_ARM, out, lattice=None)
        # Values the command line checks are ValueErrors, naming the option.
        with self.assertRaisesRegex(ValueError, "--lattice: '2x8' is not"):
            skinffd.fit(TWIST_ARM, out, lattice="2x8")
        with self.assertRaisesRegex(ValueError, "--ffd-axes: 'q'|axis 'q' is not x, y or z"):
            skinffd.fit(TWIST_ARM, out, ffd_axes="q")
        with self.assertRaisesRegex(RuntimeError, r'unknown joint "forarm" \(did you mean "forearm"\?\)'):
            skinffd.fit(TWIST_ARM, out, driver="forarm:y")
        with self.assertRaisesRegex(ValueError, "help: not a fit option"):
            skinffd.fit(TWIST_ARM, out, help=True)
        self.assertIn("--lattice", skinffd.fit.__doc__)  # help(skinffd.fit) lists the options
        with self.assertRaisesRegex(TypeError, "from_bytes: expected bytes, bytearray or memoryview, not int"):
            skinffd.Rig.from_bytes(5)  # bytes(5) would be five zero bytes

    def test_paths_lists_and_numpy_booleans(self):
        # What Python code hands over: os.PathLike paths, nested lists for
        # poses, numpy's booleans as flags (numpy.bool_ is not a bool).
        import pathlib
        euler = self.euler_poses()
        rig = skinffd.Rig(pathlib.Path(self.rig_path))
        np.testing.assert_array_equal(rig.evaluate(euler.tolist()), self.rig.evaluate(euler))
        np.testing.assert_array_equal(rig.evaluate(euler[1].tolist(), translations=None), self.rig.evaluate(euler[1]))
        out = pathlib.Path(self.tmp.name) / "flags.rig"
        report = skinffd.fit(pathlib.Path(TWIST_ARM), out, ffd_solver="none", compare=np.False_, force=np.True_,
                             threads=0)
        self.assertEqual(report["ffd_solver"], "none")
        self.assertTrue(out.exists())

    def test_arrays_of_real_numbers_only(self):
        # Floats of any width and integers convert; complex, bool and object
        # arrays are refused (they had been cast silently, complex losing its
        # imaginary part). Rig files load from bytes, bytearray and memoryview.
        euler = self.euler_poses()
        expected = self.rig.evaluate(euler)
        np.testing.assert_array_equal(self.rig.evaluate(euler.astype(np.float64)), expected)
        np.testing.assert_array_equal(self.rig.evaluate(np.zeros(euler.shape, np.int32)),
                                      self.rig.evaluate(np.zeros(euler.shape, np.float32)))
        for bad in (euler.astype(np.complex64), np.zeros(euler.shape, bool), euler.astype(object)):
            with self.assertRaisesRegex(ValueError, "euler: dtype .* is not a real number type"):
                self.rig.evaluate(bad)
        with self.assertRaisesRegex(ValueError, "translations: dtype"):
            self.rig.evaluate(euler, translations=np.zeros(euler.shape, np.complex128))
        with open(self.rig_path, "rb") as f:
            data = f.read()
        for source in (data, bytearray(data), memoryview(data)):
            np.testing.assert_array_equal(skinffd.Rig.from_bytes(source).evaluate(euler), expected)
        with self.assertRaises(TypeError):
            skinffd.Rig.from_bytes(3.5)

    def test_program_options_threads_and_force(self):
        # A text file where the rig goes is replaced only with force=True;
        # threads=1 is taken as the command line takes --threads 1.
        notes = os.path.join(self.tmp.name, "notes.rig")
        with open(notes, "w") as f:
            f.write("my notes\n")
        with self.assertRaisesRegex(RuntimeError, "notes.rig: exists and is not a rig file"):
            skinffd.fit(TWIST_ARM, notes, ffd_solver="none")
        skinffd.fit(TWIST_ARM, notes, ffd_solver="none", threads=1, force=True)
        self.assertEqual(skinffd.Rig(notes).vertex_count, 2440)
        # force applied to that call only.
        with open(notes, "w") as f:
            f.write("my notes\n")
        with self.assertRaises(RuntimeError):
            skinffd.fit(TWIST_ARM, notes, ffd_solver="none")

    def test_threads_evaluate_one_rig_at_once(self):
        # Each thread's meshes are the ones its poses give alone: the
        # evaluations share the rig, not a workspace (they had shared one
        # Evaluator with the GIL released).
        import threading
        euler = self.euler_poses()
        poses = [np.repeat(euler[i:i + 1], 200, axis=0) for i in (1, 4)]
        expected = [self.rig.evaluate(p) for p in poses]
        results, errors = {}, []
        start = threading.Barrier(2)

        def work(i):
            try:
                start.wait()  # both begin together, so their evaluations overlap
                for _ in range(10):
                    results.setdefault(i, []).append(self.rig.evaluate(poses[i]))
            except Exception as e:  # noqa: BLE001, reported below
                errors.append(e)
        threads = [threading.Thread(target=work, args=(i,)) for i in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        self.assertEqual(errors, [])
        for i in (0, 1):
            for got in results[i]:
                np.testing.assert_array_equal(got, expected[i])


def bits(a):
    """A float32 array's bits: equal only if bit for bit (-0.0 is not 0.0)."""
    a = np.ascontiguousarray(a)
    assert a.dtype == np.float32, a.dtype
    return a.view(np.uint32)


class VertexOrder(unittest.TestCase):
    """Rig(path, order_vertices=True) on Cesium Man's walk fitted with a
    lattice per joint region: against the same file loaded in its own order."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        walk = os.path.join(cls.tmp.name, "walk")
        subprocess.run([CLI, "examples", "--from-gltf", os.path.join(DATA, "khronos", "cesium_man.gltf"),
                        "--frames", "8", "-o", walk], check=True, capture_output=True)
        cls.rig_path = os.path.join(cls.tmp.name, "walk.rig")
        skinffd.fit(os.path.join(walk, "examples.json"), cls.rig_path, ffd_layout="regions", lattice="1x1x1",
                    lattice_basis="bernstein", ffd_model="linear", ffd_smoothness=0, refine=0)
        cls.plain = skinffd.Rig(cls.rig_path)
        cls.ordered = skinffd.Rig(cls.rig_path, order_vertices=True)

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def test_the_order_is_a_permutation_that_moves_vertices(self):
        self.assertIsNone(self.plain.vertex_order)
        order = self.ordered.vertex_order
        self.assertEqual(order.dtype, np.uint32)
        np.testing.assert_array_equal(np.sort(order), np.arange(self.plain.vertex_count))
        self.assertGreater(np.count_nonzero(order != np.arange(len(order))), len(order) // 2)

    def test_vertex_arrays_follow_the_order(self):
        order = self.ordered.vertex_order
        np.testing.assert_array_equal(bits(self.ordered.rest_positions), bits(self.plain.rest_positions[order]))
        # A triangle names the same vertices, by their new indices.
        np.testing.assert_array_equal(order[self.ordered.triangles], self.plain.triangles)

    def test_each_vertex_gets_the_same_bits(self):
        rng = np.random.default_rng(5)
        euler = rng.uniform(-0.6, 0.6, (3, self.plain.joint_count, 3)).astype(np.float32)
        order = self.ordered.vertex_order
        for half in (False, True):
            plain = skinffd.Rig(self.rig_path, half_deltas=half)
            with open(self.rig_path, "rb") as f:
                ordered = skinffd.Rig.from_bytes(f.read(), half_deltas=half, order_vertices=True)
            positions, normals = plain.evaluate(euler, normals=True)
            got_positions, got_normals = ordered.evaluate(euler, normals=True)
            np.testing.assert_array_equal(bits(got_positions), bits(positions[:, order]))
            np.testing.assert_array_equal(bits(got_normals), bits(normals[:, order]))
            self.assertGreater(np.abs(positions[:, order] - positions).max(), 0)  # the order is not the identity


if __name__ == "__main__":
    unittest.main()
