"""Candidate programs the scripted coder answers with (for the regulation below)."""

REGULATION = (
    "Pedestrians walk at no more than 5 km/h. A pedestrian may be on the drivable area only when a "
    "crossing is less than 5 metres away."
)

#: a missing full stop after the first rule
SYNTAX_ERROR = """\
slow if not is_pedestrian
slow if speed <= 5.
landscape if slow.
landscape -> target("/landscape").
"""

#: 'crosswalk' is not a feature type
UNKNOWN_ATOM = """\
slow if not is_pedestrian.
slow if speed <= 5.
road_ok if not is_pedestrian.
road_ok if not over(drivable_area).
road_ok if distance(crosswalk) < 5.
landscape if slow and road_ok.
landscape -> target("/landscape").
"""

#: compiles, depends on everything named, but the implication is inverted (the judge's job)
INVERTED = """\
slow if not is_pedestrian.
slow if speed <= 5.
road_ok if not is_pedestrian.
road_ok if over(drivable_area).
road_ok if distance(crossing) >= 5.
landscape if slow and road_ok.
landscape -> target("/landscape").
"""

CORRECT = """\
# pedestrians walk at no more than 5 km/h
slow if not is_pedestrian.
slow if speed <= 5.
# on the drivable area only near a crossing
road_ok if not is_pedestrian.
road_ok if not over(drivable_area).
road_ok if distance(crossing) < 5.
landscape if slow and road_ok.
landscape -> target("/landscape").
"""

#: compiles, but allows everything
TAUTOLOGY = """\
landscape if speed <= 5.
landscape if speed > 5.
landscape -> target("/landscape").
"""
