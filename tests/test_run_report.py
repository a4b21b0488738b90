def test_new_run_dir_never_reuses_a_folder(tmp_path):
    from pushwiper.run_report import new_run_dir

    first = new_run_dir(tmp_path, "run_a")
    assert first == tmp_path / "run_a"
    first.mkdir()
    second = new_run_dir(tmp_path, "run_a")
    assert second == tmp_path / "run_a-2"
    second.mkdir()
    assert new_run_dir(tmp_path, "run_a") == tmp_path / "run_a-3"
