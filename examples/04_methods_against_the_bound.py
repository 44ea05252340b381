"""Every registered method on the same few scenes, each measured against the scene's lower
bound; then a method of your own, registered in three lines, in the same evaluation.

Run: ``.venv/bin/python examples/04_methods_against_the_bound.py``
"""

from drake_mm.config import load_scenario
from drake_mm.evaluation import EvaluationConfig, evaluate, table_markdown
from drake_mm.methods import MethodContext, MethodSpec, register_method, registered_methods
from drake_mm.scenes import Scene
from rl.methods import PolicyMethod
from rl.policy import DEFAULT_POLICY


class GroundTruthOurs:
    """The shipped ``ours`` fed ground-truth object poses: how much does the noise cost?"""

    def __init__(self, mc: MethodContext):
        self.inner = PolicyMethod(
            MethodContext(
                scenario=mc.scenario, noise_scale=0.0, replan=mc.replan, policy=mc.policy
            ),
            DEFAULT_POLICY,
            6,
            "ours-gt",
        )

    def run(self, scene: Scene) -> dict:
        return self.inner.run(scene)


def main() -> None:
    scenario = load_scenario()
    names = list(registered_methods())
    for name, spec in registered_methods().items():
        print(f"{name:8s} {spec.summary}")
    register_method(MethodSpec("ours-gt", "ours with ground-truth observations", GroundTruthOurs))
    cfg = EvaluationConfig(["ours-gt", *names], episodes=10, seed=1)
    summary = evaluate(cfg, scenario, "out/examples/methods", progress=True)
    print(table_markdown(summary))


if __name__ == "__main__":
    main()
