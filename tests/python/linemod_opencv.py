"""OpenCV reference for tests/linemod.rs (parity of glint::vision and glint::linemod).

Usage: linemod_opencv.py DIR
Reads DIR/scene.png, DIR/templ_K.png + DIR/mask_K.png (K = 0..), DIR/cc_mask.png and writes:
  blur.bin (u8), sobel_dx.bin / sobel_dy.bin (i16, of blur), pyr.bin (u8, pyrDown of the
  scene), erode3.bin / dilate5.bin (u8, of cc_mask), cc4.bin / cc8.bin (i32 labels),
  quant_l0.bin / quant_l1.bin (u8, ColorGradient quantize at levels 0 and 1),
  result.json: templates (features per level) and matches of getDefaultLINE().
PNG colour images are converted BGR->RGB so channel order equals the Rust buffers.
"""
import json
import os
import sys

import cv2
import numpy as np


def main():
    d = sys.argv[1]
    threshold = float(sys.argv[2]) if len(sys.argv) > 2 else 80.0
    rgb = lambda p: cv2.cvtColor(cv2.imread(os.path.join(d, p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    gray = lambda p: cv2.imread(os.path.join(d, p), cv2.IMREAD_GRAYSCALE)
    scene = rgb("scene.png")
    h, w = scene.shape[:2]

    blur = cv2.GaussianBlur(scene, (7, 7), 0, 0, borderType=cv2.BORDER_REPLICATE)
    blur.tofile(os.path.join(d, "blur.bin"))
    cv2.Sobel(blur, cv2.CV_16S, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE).tofile(
        os.path.join(d, "sobel_dx.bin"))
    cv2.Sobel(blur, cv2.CV_16S, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE).tofile(
        os.path.join(d, "sobel_dy.bin"))
    cv2.pyrDown(scene, dstsize=(w // 2, h // 2)).tofile(os.path.join(d, "pyr.bin"))

    m = gray("cc_mask.png")
    cv2.erode(m, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE).tofile(
        os.path.join(d, "erode3.bin"))
    cv2.dilate(m, np.ones((5, 5), np.uint8), borderType=cv2.BORDER_REPLICATE).tofile(
        os.path.join(d, "dilate5.bin"))
    cv2.connectedComponents(m, connectivity=4, ltype=cv2.CV_32S)[1].astype(np.int32).tofile(
        os.path.join(d, "cc4.bin"))
    cv2.connectedComponents(m, connectivity=8, ltype=cv2.CV_32S)[1].astype(np.int32).tofile(
        os.path.join(d, "cc8.bin"))

    det = cv2.linemod.getDefaultLINE()
    # A full mask: OpenCV 5 asserts on an empty one in quantize().
    qp = det.getModalities()[0].process(scene, np.full((h, w), 255, np.uint8))
    qp.quantize().astype(np.uint8).tofile(os.path.join(d, "quant_l0.bin"))
    qp.pyrDown()
    qp.quantize().astype(np.uint8).tofile(os.path.join(d, "quant_l1.bin"))

    templates = []
    k = 0
    while os.path.exists(os.path.join(d, f"templ_{k}.png")):
        img, mask = rgb(f"templ_{k}.png"), gray(f"mask_{k}.png")
        tid, bbox = det.addTemplate([img], "obj", mask)
        if tid < 0:
            templates.append(None)
        else:
            levels = []
            for t in det.getTemplates("obj", tid):
                levels.append({"width": t.width, "height": t.height,
                               "features": [[f.x, f.y, f.label] for f in t.features]})
            templates.append({"id": tid, "bbox": list(bbox), "levels": levels})
        k += 1
    matches, _ = det.match([scene], threshold)
    result = {
        "templates": templates,
        "matches": [[mm.template_id, mm.x, mm.y, float(mm.similarity)] for mm in matches],
    }
    with open(os.path.join(d, "result.json"), "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
