"""Models: hands (procedural and Menagerie), objects and scenes, built with mujoco.MjSpec."""
