import pytest

from popddl.lang import ast


def _tv(name, typ):
    return ast.TypedVar(name, typ)


@pytest.fixture
def drawer_domain() -> ast.Domain:
    """A hand-written two-drawer domain in the tabletop vocabulary."""
    x, d = ast.Var("x"), ast.Var("d")
    return ast.Domain(
        name="drawers",
        requirements=(":typing",),
        types=(
            ast.TypeDecl("movable_item"),
            ast.TypeDecl("fixed_item"),
            ast.TypeDecl("block", "movable_item"),
            ast.TypeDecl("cup", "movable_item"),
            ast.TypeDecl("drawer", "fixed_item"),
        ),
        predicates=(
            ast.PredicateDecl("gripper_empty"),
            ast.PredicateDecl("open", (_tv("d", "drawer"),)),
            ast.PredicateDecl("in", (_tv("x", "movable_item"), _tv("d", "drawer"))),
            ast.PredicateDecl("has_dark_liquid", (_tv("c", "cup"),)),
        ),
        functions=(ast.PredicateDecl("total-reward"),),
        actions=(
            ast.Action(
                "open_drawer",
                (_tv("d", "drawer"),),
                ast.And((ast.Atom("gripper_empty"), ast.Not(ast.Atom("open", (d,))))),
                ast.AndEffect(
                    (ast.Atom("open", (d,)), ast.RewardEffect("decrease", "total-reward", 20.0))
                ),
            ),
            ast.Action(
                "take",
                (_tv("x", "block"), _tv("d", "drawer")),
                ast.And((ast.Atom("open", (d,)), ast.Atom("in", (x, d)))),
                ast.Probabilistic(
                    (
                        ast.Branch(0.7, ast.AndEffect((ast.Not(ast.Atom("in", (x, d))),))),
                        ast.Branch(0.3, ast.AndEffect(())),
                    )
                ),
            ),
        ),
    )


@pytest.fixture
def drawer_scene_dict() -> dict:
    return {
        "objects": {
            "blue_block": "block",
            "red_block": "block",
            "pink_cup": "cup",
            "green_drawer": "drawer",
            "yellow_drawer": "drawer",
        },
        "visual_state": {
            "gripper_empty()": 1,
            "open(green_drawer)": 0,
            "open(yellow_drawer)": 0,
            "in(blue_block,green_drawer)": None,
            "in(blue_block,yellow_drawer)": None,
            "in(red_block,green_drawer)": None,
            "in(red_block,yellow_drawer)": None,
            "has_dark_liquid(pink_cup)": None,
        },
    }
