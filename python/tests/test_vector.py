"""trustrl's vector environment from Python: Gymnasium's VectorEnv contract, NEXT_STEP autoreset
and seeding equal to single environments, bad input."""

import gymnasium as gym
import numpy as np
import pytest

import trustrl


@pytest.mark.parametrize(
    "env_id, threads, copy",
    [
        ("CartPole-v1", 1, True),
        ("CartPole-v1", 2, False),
        ("Pendulum-v1", 1, False),
        ("SafeCartPole-v0", 1, True),
        ("SafetyPointGoal1-v0", 2, True),
    ],
)
def test_copies_follow_single_environments_with_next_step_autoreset(env_id, threads, copy):
    n, seed = 3, 10
    vec = trustrl.make_vec(env_id, n, threads=threads, copy=copy)
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    singles = [trustrl.make(env_id) for _ in range(n)]
    obs, infos = vec.reset(seed=seed)
    assert obs.dtype == np.float32 and obs.shape == (n, *vec.single_observation_space.shape)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=seed + i)[0])
    ended = [False] * n
    rng = np.random.default_rng(0)
    episodes_ended = 0
    for t in range(2200):
        if episodes_ended >= n and t > 50:
            break
        actions = np.stack([vec.single_action_space.sample() for _ in range(n)]) if isinstance(vec.single_action_space, gym.spaces.Box) else rng.integers(0, vec.single_action_space.n, n)
        obs, rewards, terms, truncs, infos = vec.step(actions)
        assert infos["_cost"].all() and infos["cost"].dtype == np.float64
        for i, env in enumerate(singles):
            if ended[i]:
                want_obs, want = env.reset()[0], (0.0, 0.0, False, False)
                ended[i] = False
            else:
                want_obs, reward, term, trunc, info = env.step(actions[i])
                want = (reward, info["cost"], term, trunc)
                ended[i] = term or trunc
                episodes_ended += ended[i]
            np.testing.assert_array_equal(obs[i], want_obs)
            assert (rewards[i], infos["cost"][i], terms[i], truncs[i]) == want
    assert episodes_ended > 0, "the run covered autoresets"


def test_without_copies_the_buffers_are_reused_in_place():
    vec = trustrl.make_vec("CartPole-v1", 4, copy=False)
    obs0, _ = vec.reset(seed=0)
    first = obs0.copy()
    obs1, rewards, _, _, infos = vec.step(np.zeros(4, dtype=np.int64))
    assert obs1 is obs0 and not np.array_equal(obs1, first), "one buffer, overwritten by the step"
    copied = trustrl.make_vec("CartPole-v1", 4)
    a, _ = copied.reset(seed=0)
    b = copied.step(np.zeros(4, dtype=np.int64))[0]
    assert a is not b
    np.testing.assert_array_equal(a, first)
    np.testing.assert_array_equal(b, obs1)


def test_gymnasium_make_vec_uses_the_vector_entry_point():
    vec = gym.make_vec("trustrl/CartPole-v1", num_envs=4, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 4)
    assert vec.action_space.shape == (4,)
    vec.close()


def test_bad_vector_input_raises():
    with pytest.raises(ValueError, match="num_envs"):
        trustrl.make_vec("CartPole-v1", 0)
    with pytest.raises(ValueError, match="NoSuchEnv"):
        trustrl.make_vec("NoSuchEnv-v0", 2)
    cart = trustrl.make_vec("CartPole-v1", 2)
    cart.reset(seed=0)
    for bad in (np.array([0, 1, 0]), np.array([0.5, 1.0]), np.array([0, 2]), np.array([-1, 0])):
        with pytest.raises(ValueError):
            cart.step(bad)
    pend = trustrl.make_vec("Pendulum-v1", 2)
    pend.reset(seed=0)
    for bad in (np.zeros((2, 2)), np.array([[np.nan], [0.0]]), "x"):
        with pytest.raises(ValueError):
            pend.step(bad)
    pend.step(np.zeros((2, 1)))
    pend.close()
    with pytest.raises(RuntimeError, match="closed"):
        pend.step(np.zeros((2, 1)))
