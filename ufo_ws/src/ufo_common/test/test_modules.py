"""MODULES.yaml's payload: the user's guess is called mass_guess; the old key is refused."""

from pathlib import Path

import pytest
import yaml

from ufo_common.core.modules import ModuleSpecError, load_modules

PAPER = Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config' / 'modules_paper.yaml'


def paper_with_payload(payload: dict) -> dict:
    data = yaml.safe_load(PAPER.read_text())
    data['payload'] = payload
    return data


def test_the_guess_is_taken_and_replaces_the_per_module_rule():
    rule = load_modules(PAPER)
    assert rule.payload_mass_guess is None
    assert rule.estimated_payload_mass(6) == pytest.approx(6 * rule.payload_mass_per_module)
    guess = load_modules(paper_with_payload({'mass_guess': 0.208}))
    assert guess.estimated_payload_mass(6) == 0.208


def test_the_old_key_is_refused_with_one_line_naming_the_new_one(tmp_path):
    path = tmp_path / 'MODULES.yaml'
    path.write_text(yaml.safe_dump(paper_with_payload({'mass': 0.208})))
    with pytest.raises(ModuleSpecError) as caught:
        load_modules(path)
    assert len(str(caught.value).splitlines()) == 1
    assert str(caught.value).startswith('payload.mass: renamed payload.mass_guess')


@pytest.mark.parametrize('payload', [{}, {'mass_guess': 0.2, 'mass_per_module': 0.05}])
def test_exactly_one_guess(payload):
    with pytest.raises(ModuleSpecError, match='exactly one of mass_guess or mass_per_module'):
        load_modules(paper_with_payload(payload))
