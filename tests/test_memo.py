"""flatdesign.memo and its four users: once per live key, freed with the key, no identity reuse, thread-safe."""

import copy
import dataclasses
import gc
import pickle
import threading
import weakref

import pytest
from plants.point_mass import MODEL

from flatdesign import memo
from flatdesign.control import inner_loop as inner_loop_module
from flatdesign.memo import Memo
from flatdesign.report import derivation as report_derivation
from flatdesign.simulation.simulator import plant_step_function
from flatdesign.symbolic import derivation as symbolic_derivation

THREADS = 8
#: Keys freed and made again: CPython puts new objects at freed addresses, so some land on a dead key's.
DEAD_KEYS = 1000


class Key:
    """An ordinary class: a ``__dict__`` and weak references."""


@dataclasses.dataclass(frozen=True)
class FrozenKey:
    n: int


@dataclasses.dataclass(frozen=True, slots=True)
class SlotsKey:
    n: int


def _fresh_model():
    """A new PlantModel object equal in everything to the point mass, so nothing has been stored for it."""
    return dataclasses.replace(MODEL)


def _counting(monkeypatch, module, name):
    calls = []
    real = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_models_derivation_is_computed_once(monkeypatch):
    calls = _counting(monkeypatch, symbolic_derivation, "_derive_cached")
    model = _fresh_model()
    first = symbolic_derivation.derive_model(model)
    assert symbolic_derivation.derive_model(model) is first
    loop = inner_loop_module.inner_loop(model)  # the inner loop takes the model's derivation from the memo too
    assert loop.derivation is first and inner_loop_module.inner_loop(model) is loop
    assert len(calls) == 1
    other = _fresh_model()
    assert symbolic_derivation.derive_model(other) is not first  # by identity, not by equality
    assert len(calls) == 2


def test_each_memo_keeps_its_own_result_per_extra_arguments():
    key, squares, cubes = Key(), Memo("squares"), Memo("cubes")
    assert squares.get(key, lambda: 4) == 4
    assert cubes.get(key, lambda: 8) == 8
    assert squares.get(key, lambda: 0) == 4
    assert squares.get(key, lambda: 9, extra=(3,)) == 9
    assert squares.get(key, lambda: 0, extra=(3,)) == 9


def test_a_collected_model_frees_its_entries(monkeypatch):
    """The derivation, the inner loop (which refers back to its model), the plant step and the proofs go with the model."""
    monkeypatch.setattr(report_derivation.proofs, "verify", lambda D: {"stand-in": Key()})
    # and past the disk cache, which would otherwise keep the stand-in for this derivation
    monkeypatch.setattr(report_derivation.proofs, "cached_symbolic", lambda name, inputs, compute, kind: compute())
    model = _fresh_model()
    D = symbolic_derivation.derive_model(model)
    loop = inner_loop_module.inner_loop(model)
    step = plant_step_function(model, 0.01)
    proofs = report_derivation.verified_proofs(D)
    refs = [weakref.ref(obj) for obj in (model, D, loop, proofs["stand-in"])]
    assert loop.model is model and plant_step_function(model, 0.01) is step
    del model, D, loop, step, proofs
    gc.collect()
    assert [r() is None for r in refs] == [True] * len(refs)


def test_a_key_at_a_dead_keys_address_starts_empty():
    squares = Memo("squares")
    keys = [Key() for _ in range(DEAD_KEYS)]
    for i, key in enumerate(keys):
        squares.get(key, lambda i=i: ("dead", i))
    addresses = {id(key) for key in keys}
    del keys, key
    new = [Key() for _ in range(DEAD_KEYS)]
    reused = [key for key in new if id(key) in addresses]
    if not reused:
        pytest.skip("no new object took a dead key's address")
    assert {squares.get(key, lambda: "new") for key in reused} == {"new"}


def test_a_copy_of_a_key_starts_empty():
    squares = Memo("squares")
    for key in (Key(), FrozenKey(3)):
        assert squares.get(key, lambda: "original") == "original"
        for twin in (copy.copy(key), copy.deepcopy(key), pickle.loads(pickle.dumps(key))):
            assert squares.get(twin, lambda: "copy") == "copy"
        assert squares.get(key, lambda: "again") == "original"


def test_a_derivations_pickle_is_the_same_with_or_without_stored_proofs(monkeypatch):
    """Its bytes are the cache key of its held-flow proof: a stored result must not change them."""
    monkeypatch.setattr(report_derivation.proofs, "verify", lambda D: {})
    D = symbolic_derivation.derive_model(_fresh_model())
    before = pickle.dumps(D, protocol=4)
    report_derivation.verified_proofs(D)
    assert memo.ENTRY in vars(D)
    assert pickle.dumps(D, protocol=4) == before


def test_threads_asking_at_once_compute_once():
    memo_, key, calls, barrier = Memo("slow"), FrozenKey(1), [], threading.Barrier(THREADS)
    started = threading.Event()

    def compute():
        calls.append(1)
        started.set()
        threading.Event().wait(0.2)  # the others arrive while this computes
        return object()

    results = [None] * THREADS

    def ask(i):
        barrier.wait()
        results[i] = memo_.get(key, compute)

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and started.is_set()
    assert all(r is results[0] for r in results)


def test_two_threads_attaching_a_keys_first_entry_at_once_share_one():
    """Both threads find no entry, then attach one: the second must take the first's, not replace it."""
    barrier = threading.Barrier(2, timeout=10)

    class RacingDict(dict):
        """A key's ``__dict__`` whose first two look-ups of the entry both happen before either attaches one."""

        first_lookups = 0

        def get(self, name, default=None):
            found = super().get(name, default)
            if name == memo.ENTRY and RacingDict.first_lookups < 2:
                RacingDict.first_lookups += 1
                barrier.wait()  # each thread has read "no entry" before either goes on
            return found

    key, calls, results = Key(), [], []
    key.__dict__ = RacingDict()
    memo_ = Memo("raced")

    def ask():
        results.append(memo_.get(key, lambda: calls.append(1) or object()))

    threads = [threading.Thread(target=ask) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert RacingDict.first_lookups == 2
    assert len(calls) == 1 and results[0] is results[1]


def test_threads_deriving_one_new_model_get_one_derivation(monkeypatch):
    calls = _counting(monkeypatch, symbolic_derivation, "_derive_cached")
    model, barrier, results = _fresh_model(), threading.Barrier(THREADS), []

    def ask():
        barrier.wait()
        results.append(inner_loop_module.inner_loop(model))

    threads = [threading.Thread(target=ask) for _ in range(THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == THREADS and all(r is results[0] for r in results)
    assert len(calls) == 1


def test_a_failed_computation_stores_nothing():
    memo_, key = Memo("flaky"), Key()

    def fail():
        raise ValueError("no")

    with pytest.raises(ValueError):
        memo_.get(key, fail)
    assert memo_.get(key, lambda: "now") == "now"


@pytest.mark.parametrize("key", [SlotsKey(2), "text", (1, 2), Key], ids=["slots", "str", "tuple", "class"])
def test_a_key_that_cannot_hold_results_is_computed_every_time(key):
    memo_, calls = Memo("plain"), []
    for _ in range(2):
        assert memo_.get(key, lambda: calls.append(1) or len(calls)) == len(calls)
    assert len(calls) == 2


def test_every_key_type_of_the_package_holds_results(ddwmr_derivation):
    """PlantModel and Derivation, the keys of the four memos, have a __dict__ and weak references."""
    for key in (MODEL, ddwmr_derivation):
        weakref.ref(key)
        assert isinstance(vars(key), dict)


def test_a_non_model_is_still_refused_by_the_stage_not_the_memo():
    from flatdesign.errors import PlantDescriptionError
    with pytest.raises(PlantDescriptionError, match="expected a PlantModel"):
        inner_loop_module.inner_loop("ddwmr")
