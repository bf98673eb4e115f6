// Reading photometric-stereo captures from disk: DiLiGenT's folder layout and
// flawforge's own rig file.
//
// DiLiGenT layout (a folder):
//   light_directions.txt   one "x y z" per line, unit vector toward the light,
//                          camera frame (x right, y up, z toward the camera)
//   light_intensities.txt  one "r g b" per line (optional: all 1)
//   filenames.txt          one image name per line (optional: the sorted *.png
//                          files other than mask.png)
//   mask.png               nonzero on the object (optional: every pixel)
//   the images             16-bit (or 8-bit) PNG, linear
// Blank lines and lines starting with '#' are skipped in the text files.
//
// Rig file (YAML; a folder holding rig.yaml, or the .yaml file itself):
//   lights:
//     - {direction: [x, y, z], intensity: [r, g, b]}
//     - {azimuth_deg: 45, elevation_deg: 45, intensity: 1.0}
//   images: [img0.png, img1.png]   # one per light, relative to the rig file
//   mask: mask.png                 # optional
//   material: {type: principled, metallic: 1, roughness: 0.35}   # optional; or {file: m.yaml}
//   camera: {type: telecentric}    # or {type: pinhole, fx_px, fy_px, cx_px, cy_px}
// Azimuth is measured in the image plane from +x toward +y (counter-clockwise
// as seen from the camera), elevation from the image plane toward the camera:
// direction = (cos el cos az, cos el sin az, sin el). Directions are normalised.
// `material` (the keys of a scene's `material:`) is the material solver's
// default material; `camera` gives it the view directions (telecentric, the
// default: +z everywhere; pinhole: toward the camera centre, principal point
// by default the image centre, distortion ignored). Unknown keys are errors
// with file:line.
#pragma once

#include <string>

#include "flawforge/ps/solver.h"

namespace flawforge::ps {

// Reads a capture from a DiLiGenT folder, a folder with rig.yaml, or a rig
// .yaml file. Images are linear: kept as 16-bit codes (image_scale 1 / 65535)
// when every one is a 16-bit grey or colour image, else converted to float
// (8-bit / 255, 16-bit / 65535, float as stored); the result passes
// CheckCapture. Throws flawforge::Error (which file, which line, how to fix)
// on anything malformed or missing.
Capture ReadCapture(const std::string& path);

// Reads a DiLiGenT-layout folder (see above).
Capture ReadDiligentCapture(const std::string& dir);

// Reads a flawforge rig file (see above).
Capture ReadRigCapture(const std::string& rig_path);

}  // namespace flawforge::ps
