"""The plain-float and memoised fast paths give what the general code gives.

Each fast path of the dry run (rhomorph_planner's morphpivoting calls them after every move)
is checked here against the implementation it shortcuts, over seeded random fleets and θ:
the contacts of a few free edges in plain floats against the chunked numpy comparison, the
lattice cells from the unit complex frames against the 3x3 products, and the forward
kinematics memo (same Poses for the same θ, read-only arrays, new ones for other θ).
"""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from rhomorph_kinematics import contacts, lattice
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.errors import KinematicsError
from rhomorph_kinematics.tree import KinematicTree


def _polyomino(n: int, rng: random.Random) -> dict[int, tuple[int, int]]:
    cells = [(0, 0)]
    while len(cells) < n:
        x, y = rng.choice(cells)
        dx, dy = rng.choice(((1, 0), (-1, 0), (0, 1), (0, -1)))
        if (x + dx, y + dy) not in cells:
            cells.append((x + dx, y + dy))
    return {i + 1: c for i, c in enumerate(cells)}


def _fleets(seed: int, count: int, sizes: tuple[int, int]):
    rng = random.Random(seed)
    for _ in range(count):
        cells = _polyomino(rng.randint(*sizes), rng)
        orient = {m: rng.randrange(4) for m in cells}
        config = lattice.configuration_from_lattice(cells, orient, root=rng.choice(sorted(cells)))
        yield rng, config


def test_few_edge_contacts_equal_the_numpy_comparison(monkeypatch: pytest.MonkeyPatch) -> None:
    found = 0
    for rng, config in _fleets(41, 200, (3, 4)):
        # unlatch some loops (free edges that coincide) and bend some modules (near misses)
        cut = KinematicTree.build(config).cut_connections
        conns = config.connections - {c for c in cut if rng.random() < 0.7}
        config = type(config)(config.modules, conns, config.root, config.root_edge)
        thetas = {m: (math.pi / 2 + rng.uniform(-0.06, 0.06) if rng.random() < 0.5 else math.pi / 2)
                  for m in config.modules}
        tree = KinematicTree.build(config)
        poses = tree.forward(thetas)
        for tol_mm, tol_deg in ((6.0, 4.0), (2.0, 2.0), (0.5, 0.5)):
            latched = {end for c in config.connections for end in c.ends()}
            free = contacts.free_edges(poses.ids, poses.e0_edge, latched)
            assert len(free.rows) <= contacts._FEW
            few = contacts.coincident_edges(poses.vertex_array, free, tol_mm, tol_deg)
            monkeypatch.setattr(contacts, "_FEW", 0)
            general = contacts.coincident_edges(poses.vertex_array, free, tol_mm, tol_deg)
            monkeypatch.undo()
            assert few == general
            # find_contacts lists a few free edges in plain Python (no FreeEdges arrays)
            assert contacts.find_contacts(config, poses, tol_mm, tol_deg) == general
            found += len(few)
    assert found >= 20  # contacts were found, not only their absence


def test_cells_from_poses_equal_the_frame_products() -> None:
    checked = refused = 0
    for rng, config in _fleets(42, 60, (1, 12)):
        poses = KinematicTree.build(config).forward()
        got = lattice.cells_from_poses(config, poses)
        want = lattice.cells_from_frames(poses.frames, poses.e0_edge, lattice.base_to_lattice(config))
        assert got == want
        assert got == {m: (s.cell, s.orientation) for m, s in config.modules.items()}
        checked += 1
        # off the lattice: both refuse (naming the same module) or both find the same cells
        bent = KinematicTree.build(config).forward({m: math.pi / 2 + 0.2 for m in config.modules})
        try:
            want = lattice.cells_from_frames(bent.frames, bent.e0_edge, lattice.base_to_lattice(config))
        except KinematicsError as err:
            with pytest.raises(KinematicsError) as fast:
                lattice.cells_from_poses(config, bent)
            assert str(fast.value).split(":")[0] == str(err).split(":")[0]
            refused += 1
        else:
            assert lattice.cells_from_poses(config, bent) == want
    assert checked == 60 and refused >= 20


def test_forward_memo_shares_read_only_poses_for_the_same_theta() -> None:
    for rng, config in _fleets(44, 10, (3, 8)):
        tree = KinematicTree.build(config)
        th = {m: rng.uniform(THETA_MIN, THETA_MAX) for m in config.modules}
        first = tree.forward(th)
        again = tree.forward(dict(th))
        assert again is first
        for arr in (first.u, first.z, first.sigma_array, first.theta_array, first.vertex_array,
                    first.center_array):
            assert not arr.flags.writeable
        other = tree.forward({**th, config.root: th[config.root] + 0.01})
        assert other is not first
        fresh = KinematicTree.build(config).forward(th)
        assert np.array_equal(first.vertex_array, fresh.vertex_array)
        # an array argument is copied: the caller's stays writable and later edits change nothing
        row = np.array([th[m] for m in tree.order])
        poses = tree.forward(row)
        assert row.flags.writeable
        row[:] = math.pi / 2
        assert np.array_equal(poses.theta_array, [th[m] for m in tree.order])


def test_derived_configurations_equal_the_fully_checked_ones() -> None:
    """with_thetas and disconnect skip __post_init__'s structure checks (nothing they check can
    change): the result equals the configuration built and checked from scratch, and θ is
    still range-checked."""
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    from rhomorph_kinematics.errors import ThetaOutOfRangeError
    for rng, config in _fleets(45, 30, (2, 9)):
        th = {m: rng.uniform(THETA_MIN, THETA_MAX) for m in rng.sample(sorted(config.modules), 2)}
        fast = config.with_thetas(th)
        mods = {m: ModuleSpec(m, th.get(m, s.theta), s.cell, s.orientation) for m, s in config.modules.items()}
        full = Configuration(mods, config.connections, config.root, config.root_edge)
        assert fast == full and hash(fast) == hash(full)
        assert list(fast.modules) == list(full.modules)
        c = rng.choice(sorted(config.connections))
        cut = config.disconnect(c)
        assert cut == Configuration(config.modules, config.connections - {c}, config.root, config.root_edge)
        with pytest.raises(ThetaOutOfRangeError):
            config.with_thetas({config.root: THETA_MAX + 0.1})
        with pytest.raises(ThetaOutOfRangeError):
            config.with_thetas({config.root: float("nan")})


def test_sigmas_and_the_fks_own_w_are_what_the_full_fk_computes() -> None:
    """The dry run takes σ from `tree.sigmas` (not a whole FK: `forward(θ).sigma`), and the
    IK's residual at an FK from the e^{iσ} the FK made (not np.exp(1j σ) again): bit for bit
    the same numbers."""
    from rhomorph_kinematics import ik
    checked = 0
    for rng, config in _fleets(46, 30, (2, 9)):
        tree = KinematicTree.build(config)
        th = {m: rng.uniform(THETA_MIN, THETA_MAX) for m in config.modules}
        poses = tree.forward(th)
        assert tree.sigmas(th) == poses.sigma
        assert list(tree.sigmas(th)) == list(poses.sigma)
        assert np.array_equal(poses._w, np.exp(1j * poses.sigma_array))
        assert poses._w.tobytes() == np.exp(1j * poses.sigma_array).tobytes()
        free = [(m, e) for m in config.modules for e in range(4) if config.connection_at(m, e) is None]
        (a, ea), (b, eb) = rng.sample([x for x in free], 2)
        if a == b:
            continue
        from rhomorph_kinematics.configuration import Connection
        problem = ik._Problem(tree, [Connection(a, ea, b, eb)], sorted(config.modules))
        assert problem.errors_at(poses) == problem.errors(np.array([th[m] for m in tree.order]))
        checked += 1
    assert checked >= 15


def test_overlapping_pairs_of_a_few_modules_equal_the_per_pair_depths() -> None:
    """overlapping_pairs of up to 4 modules runs every pair through the separating axes
    unfiltered (the morph IK's overlap refusal at 3 modules): the pairs and depths of the
    per-pair `penetration_mm`, at random θ (folded loops overlap), and the filtered pass's
    answer on the same poses."""
    import itertools

    from rhomorph_kinematics import collision
    hits = 0
    for rng, config in _fleets(47, 150, (2, 5)):
        tree = KinematicTree.build(config)
        th = {m: rng.choice((THETA_MIN, THETA_MAX, rng.uniform(THETA_MIN, THETA_MAX)))
              for m in config.modules}
        poses = tree.forward(th)
        want = []
        for i, j in itertools.combinations(range(len(tree.order)), 2):
            depth = collision.penetration_mm(poses.vertex_array[i], poses.vertex_array[j])
            if depth > 0.5:
                want.append((*sorted((tree.order[i], tree.order[j])), depth))
        got = collision.overlapping_pairs(poses, 0.5)
        assert [g[:2] for g in got] == [w[:2] for w in sorted(want)]
        assert [g[2] for g in got] == pytest.approx([w[2] for w in sorted(want)], abs=1e-9)
        _, ii, jj, depths = collision._near_pair_depths(poses.vertex_array[None], poses.center_array[None])
        filtered = sorted((*sorted((tree.order[i], tree.order[j])), d)
                          for i, j, d in zip(ii.tolist(), jj.tolist(), depths.tolist()) if d > 0.5)
        assert got == filtered
        hits += bool(got)
    assert 10 <= hits <= 140, hits


def test_connection_residual_in_plain_floats_is_the_2_vector_formula() -> None:
    """connection_residual (the dry run's alignment and separation checks, the loop residuals)
    in plain floats gives, bit for bit, what edge_midpoint_direction's 2-vectors give, for
    every free edge pair at random θ."""
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_kinematics.tree import connection_residual
    checked = 0
    for rng, config in _fleets(48, 25, (2, 7)):
        tree = KinematicTree.build(config)
        poses = tree.forward({m: rng.uniform(THETA_MIN, THETA_MAX) for m in config.modules})
        edges = [(m, e) for m in config.modules for e in range(4)]
        for (a, ea), (b, eb) in rng.sample([(x, y) for x in edges for y in edges if x[0] < y[0]], 6):
            c = Connection(a, ea, b, eb)
            ma, da = poses.edge_midpoint_direction(a, ea)
            mb, db = poses.edge_midpoint_direction(b, eb)
            dang = (da - db - math.pi + math.pi) % (2 * math.pi) - math.pi
            got = connection_residual(poses, c)
            assert got.position_mm == float(np.hypot(*(ma - mb)))
            assert got.angle_deg == abs(math.degrees(dang))
            checked += 1
    assert checked >= 100


def test_base_to_lattice_floats_are_the_matrix_entries() -> None:
    """cells_from_poses reads the base-to-lattice transform as four floats: exactly the entries
    of base_to_lattice's 3x3 matrix, for every root cell side and orientation."""
    checked = 0
    for rng, config in _fleets(49, 40, (1, 5)):
        for root_edge in range(4):
            c = config.with_root(config.root, root_edge)
            b = lattice.base_to_lattice(c)
            assert lattice._base_to_lattice_floats(c) == (b[0, 0], b[1, 0], b[0, 2], b[1, 2])
            checked += 1
    assert checked == 160


def _compose_unfolded(tree: KinematicTree, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pointer-jumping FK as written before its constants were folded (c1·(a·w), −dir,
    the root's frame assigned)."""
    from rhomorph_kinematics.constants import A_MM
    w = np.exp(1j * sigma)
    wp = w[..., tree._parent_idx]
    z = tree._c0 + tree._c1 * (A_MM * wp)
    u = -tree._dir * np.where(tree._k_odd, wp, 1.0)
    u[..., tree._is_root] = 1.0
    z[..., tree._is_root] = 0.0
    for anc in tree._jumps:
        ua = u[..., anc]
        z = z[..., anc] + ua * z
        u = ua * u
    return u, z


def test_folded_fk_constants_give_the_same_frames_bit_for_bit() -> None:
    """_compose_w with c1·a and −dir (root 1) folded into constants: the frames of the
    unfolded formula, bit for bit, one θ row and batches, chains deep enough for several
    pointer jumps."""
    for rng, config in _fleets(50, 40, (1, 12)):
        tree = KinematicTree.build(config)
        rows = np.array([[rng.uniform(THETA_MIN, THETA_MAX) for _ in tree.order] for _ in range(7)])
        sigma = np.where(tree._odd_e0, np.pi - rows, rows)
        for s in (sigma[0], sigma):
            u, z, _ = tree._compose_w(s)
            u0, z0 = _compose_unfolded(tree, s)
            assert u.tobytes() == u0.tobytes() and z.tobytes() == z0.tobytes()


def test_with_cells_equals_the_fully_checked_configuration() -> None:
    """Configuration.with_cells (the dry run's cells from FK after a step) checks only the
    cells and orientations: the result equals the configuration built and checked from
    scratch (same modules in the same order, θ, connections, name, base frame, hash), and a
    cell that is not two ints or an orientation outside 0..3 is refused."""
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    from rhomorph_kinematics.errors import ConfigurationFileError
    for rng, config in _fleets(51, 30, (1, 9)):
        config = config.with_thetas({m: rng.uniform(THETA_MIN, THETA_MAX) for m in config.modules})
        cells = {m: ((rng.randint(-9, 9), rng.randint(-9, 9)), rng.randrange(4)) for m in config.modules}
        fast = config.with_cells(cells)
        mods = {m: ModuleSpec(m, s.theta, cells[m][0], cells[m][1]) for m, s in config.modules.items()}
        full = Configuration(mods, config.connections, config.root, config.root_edge,
                             name=config.name, base_frame=config.base_frame)
        assert fast == full and hash(fast) == hash(full)
        assert list(fast.modules) == list(full.modules)
        assert (fast.name, fast.base_frame) == (full.name, full.base_frame)
        assert all(fast.modules[m].__dict__ == full.modules[m].__dict__ for m in config.modules)
        m = rng.choice(sorted(config.modules))
        for bad in (((1.0, 2), 0), ((1, 2), 4), ((1, True), 0)):
            with pytest.raises(ConfigurationFileError):
                config.with_cells({**cells, m: bad})


def test_ik_residual_at_an_fk_in_one_pass_is_the_two_sided_formula() -> None:
    """_Problem.errors_at computes both ends of every constraint in one array: the worst
    midpoint distance and antiparallel error of the two-sided formula, bit for bit."""
    from rhomorph_kinematics import ik
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_kinematics.constants import A_MM
    checked = 0
    for rng, config in _fleets(52, 40, (2, 8)):
        tree = KinematicTree.build(config)
        poses = tree.forward({m: rng.uniform(THETA_MIN, THETA_MAX) for m in config.modules})
        edges = [(m, e) for m in config.modules for e in range(4)]
        pairs = [(x, y) for x in edges for y in edges if x[0] < y[0]]
        cons = [Connection(a, ea, b, eb) for (a, ea), (b, eb) in rng.sample(pairs, rng.randint(1, 3))]
        p = ik._Problem(tree, cons, sorted(config.modules))
        w = np.exp(1j * poses.sigma_array)
        u, z, ia, ib = poses.u, poses.z, p.ia, p.ib
        mid_a = z[ia] + u[ia] * (p.c0a + p.c1a * A_MM * w[ia])
        mid_b = z[ib] + u[ib] * (p.c0b + p.c1b * A_MM * w[ib])
        dir_a = u[ia] * p.da * np.where(p.oa, w[ia], 1.0)
        dir_b = u[ib] * p.db * np.where(p.ob, w[ib], 1.0)
        want = (float(np.max(np.abs(mid_a - mid_b))),
                float(np.degrees(np.max(np.abs(np.angle(dir_a / (-dir_b)))))))
        assert p.errors_at(poses) == want
        checked += 1
    assert checked == 40


def test_trusted_connection_is_the_checked_one() -> None:
    """Connection.trusted (the move generator's edge pairs, ends read from a checked
    configuration, a < b) is the object the checking constructor makes: equal, same hash,
    same fields, same order."""
    from rhomorph_kinematics.configuration import Connection
    rng = random.Random(53)
    for _ in range(200):
        a, b = sorted(rng.sample(range(0, 0x10000), 2))
        ea, eb = rng.randrange(4), rng.randrange(4)
        fast, full = Connection.trusted(a, ea, b, eb), Connection(a, ea, b, eb)
        assert fast == full and hash(fast) == hash(full) and fast.__dict__ == full.__dict__
        assert not fast < full and not full < fast and str(fast) == str(full)


def test_connect_of_free_edges_equals_the_checked_connect() -> None:
    """`Configuration.connect_free` (the dry run's Connect after IdentifyEdges) gives the
    configuration `connect` builds and checks from scratch, for every pair of free edges of
    different modules (same modules in the same order, connections, root, hash), and still
    refuses an end that is latched, as `connect` does."""
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_kinematics.errors import EdgeAlreadyLatchedError
    compared = refused = 0
    for rng, config in _fleets(54, 20, (2, 7)):
        free = [(m, e) for m in config.modules for e in range(4) if config.connection_at(m, e) is None]
        for (a, ea), (b, eb) in [(x, y) for i, x in enumerate(free) for y in free[i + 1:] if x[0] != y[0]]:
            c = Connection(a, ea, b, eb)
            fast, full = config.connect_free(c), config.connect(c)
            assert fast == full and hash(fast) == hash(full)
            assert list(fast.modules) == list(full.modules) and fast.connections == full.connections
            assert (fast.root, fast.root_edge, fast.name) == (full.root, full.root_edge, full.name)
            compared += 1
        latched = rng.choice(sorted(config.connections))
        (m, e), _ = latched.ends()
        other = next(((n, f) for n, f in free if n != m), None)
        if other is not None:
            c = Connection(m, e, *other)
            for connect in (config.connect, config.connect_free):
                with pytest.raises(EdgeAlreadyLatchedError):
                    connect(c)
            refused += 1
    assert compared >= 200 and refused >= 10


def test_sigmas_of_a_mapping_in_plain_floats_are_the_numpy_formula() -> None:
    """`tree.sigmas` of a θ mapping (plain floats, π − θ where E0 is odd) gives, bit for bit,
    what np.where(odd, π − θ, θ) gives, and still refuses a θ that is not finite."""
    from rhomorph_kinematics.errors import ThetaOutOfRangeError
    checked = 0
    for rng, config in _fleets(55, 30, (2, 9)):
        tree = KinematicTree.build(config)
        th = {m: rng.uniform(THETA_MIN, THETA_MAX) for m in config.modules}
        arr = np.array([th[m] for m in tree.order])
        want = np.where(tree._odd_e0, np.pi - arr, arr)
        got = tree.sigmas(th)
        assert list(got) == tree.order
        assert np.array(list(got.values())).tobytes() == want.tobytes()
        checked += int(any(tree._odd_e0))
        with pytest.raises(ThetaOutOfRangeError):
            tree.sigmas({**th, tree.order[-1]: float("nan")})
    assert checked >= 10


def test_with_thetas_of_every_module_some_unchanged_equals_the_checked_configuration() -> None:
    """`with_thetas` of a map naming every module (the dry run's goal and back θ: most of them
    unchanged) keeps the unchanged modules' specs and re-checks the others: equal to the
    configuration built and checked from scratch, the changed θ still range-checked."""
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    from rhomorph_kinematics.errors import ThetaOutOfRangeError
    kept = 0
    for rng, config in _fleets(56, 30, (2, 8)):
        th = config.thetas()
        for m in rng.sample(sorted(th), rng.randint(0, len(th) - 1)):
            th[m] = rng.uniform(THETA_MIN, THETA_MAX)
        fast = config.with_thetas(th)
        mods = {m: ModuleSpec(m, th[m], s.cell, s.orientation) for m, s in config.modules.items()}
        full = Configuration(mods, config.connections, config.root, config.root_edge)
        assert fast == full and hash(fast) == hash(full) and list(fast.modules) == list(full.modules)
        assert all(fast.modules[m].theta == th[m] for m in th)
        kept += sum(fast.modules[m] is config.modules[m] for m in th)
        with pytest.raises(ThetaOutOfRangeError):
            config.with_thetas({**config.thetas(), config.root: THETA_MAX + 0.1})
    assert kept >= 30
