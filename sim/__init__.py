"""MuJoCo execution of costaware plans: arena building, wheel control, closed/open-loop runs."""
