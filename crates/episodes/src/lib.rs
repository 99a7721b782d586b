//! HM3D-S episode datasets: habitat PointNav-v1 json.gz reading/writing and the episode generator
