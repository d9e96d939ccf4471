"""The teaching module recomputes the paper's example table (with REFERENCE's fix at t = 7)."""
from darom.delay.example import augmented_state_example


def test_paper_example_table():
    df = augmented_state_example()
    assert df["omega_t"].tolist() == [0, 1, 0, 1, 2, 3, 4, 0]
    assert df["o_t"].tolist() == ["s1", "s1", "s3", "s3", "s3", "s3", "s3", "s8"]
    # the paper prints the buffer oldest first with masked zeros omitted
    assert df["u_t"].tolist()[:6] == ["[]", "[a1]", "[]", "[a3]", "[a3, a4]", "[a3, a4, a5]"]
    assert df["u_t"].iloc[7] == "[]"


def test_other_delays_change_the_table():
    df = augmented_state_example([2, 2, 2, 2])
    assert df["omega_t"].tolist() == [1, 2, 2, 2]  # s_0 from reset is the fallback until s_1 lands
    assert df["o_t"].tolist() == ["s0", "s0", "s1", "s2"]
