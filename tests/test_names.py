import pytest

from gazeteach.names import ClassNameError, safe_dirname, validate_class_name


@pytest.mark.parametrize(
    "raw,expected",
    [
        ("Mug", "mug"),
        ("  coffee   mug ", "coffee mug"),
        ("Tasse", "tasse"),
        ("hole-puncher", "hole-puncher"),
        ("Würfel", "würfel"),
    ],
)
def test_valid_names(raw, expected):
    assert validate_class_name(raw) == expected


@pytest.mark.parametrize(
    "raw,fragment",
    [
        ("", "empty"),
        ("   ", "empty"),
        (None, "no class name"),
        ("a" * 41, "at most 40"),
        ("a/b", "path separator"),
        ("..\\x", "path separator"),
        ("..", "path separator"),
        ("mu\x00g", "path separator"),
        ("tab\x07", "control"),
        ("mug!", "characters other than"),
        ("42", "only a number"),
        (7, "must be text"),
    ],
)
def test_invalid_names_say_why(raw, fragment):
    with pytest.raises(ClassNameError) as e:
        validate_class_name(raw)
    assert fragment in str(e.value)


def test_safe_dirname_never_escapes_and_never_collides():
    names = ["mug", "coffee mug", "coffee_mug", "würfel", "wurfel"]
    dirs = [safe_dirname(validate_class_name(n)) for n in names]
    assert len(set(dirs)) == len(dirs)
    assert all("/" not in d and "\\" not in d and d not in (".", "..") for d in dirs)
    assert safe_dirname("mug") == "mug"
