"""Short reprs (#24): a result, its trajectory, a problem and a lap print in a line, not in
tens of thousands of characters; a result is a table in Jupyter."""

from damper_casadi.fit.problem_file import load_problem


def test_results_problems_laps_and_trajectories_print_in_a_line():
    prob = load_problem("half4_linear", quick=True)
    res = prob.solve()
    for obj, head in ((res, "FitResult("), (res.trajectory, "Trajectory("), (prob, "FitProblem("),
                      (prob.lap, "Lap(")):
        text = repr(obj)
        assert text.startswith(head) and len(text) < 600 and "\n" not in text, text
    assert "Solve_Succeeded" in repr(res) and "c=" in repr(res)
    html = res._repr_html_()
    assert "<table>" in html and "optimum" in html and "half4_linear" in html
