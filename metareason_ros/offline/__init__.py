"""The offline library: what research and model building run, never a robot.

Optimum search, dataset generation, training, evaluation, studies, reports and benchmarks, in
pipeline order. It builds on the live library (metareason_ros.core); core/ and nodes/ never
import it (test/test_layout.py checks).
"""
