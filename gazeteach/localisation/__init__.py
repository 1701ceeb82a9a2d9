"""The seed's earlier localisation systems: gaze mapped by fiducial markers (IROS'20), gaze-distilled
2D location proposals (IROS'20) and gaze-only windows classified and boxed without an image (IRC'22).
They need no depth camera; ``gazeteach bench localisation`` compares them with 3D segmentation."""
