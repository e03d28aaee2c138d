#!/usr/bin/env python3
"""Reference average precision for countertop-detect's tests.

Usage: reference_ap.py INPUT.json OUTPUT.json

INPUT: {"num_classes": K, "coco": bool,
        "gts":  [{"frame", "class", "voc": [x1, y1, x2, y2] (1-based inclusive),
                  "coco": [x, y, w, h], "difficult": bool}],
        "dets": [{"frame", "class", "score", "voc": [...], "coco": [...]}]}
OUTPUT: {"voc07": [ap or null per class], "voc10": [...], "coco": [...] (if asked)}

VOC: a faithful port of py-faster-rcnn's lib/datasets/voc_eval.py (voc_ap and the matching
loop of voc_eval), with the annotation and detection files replaced by the lists above.
COCO: pycocotools' COCOeval on bbox at the single IoU 0.5, 101 recall points, one area range,
no per-image detection limit in practice.
"""
import json
import sys

import numpy as np


def voc_ap(rec, prec, use_07_metric=False):
    """ap = voc_ap(rec, prec, [use_07_metric]) -- verbatim from py-faster-rcnn."""
    if use_07_metric:
        # 11 point metric
        ap = 0.
        for t in np.arange(0., 1.1, 0.1):
            if np.sum(rec >= t) == 0:
                p = 0
            else:
                p = np.max(prec[rec >= t])
            ap = ap + p / 11.
    else:
        # correct AP calculation
        # first append sentinel values at the end
        mrec = np.concatenate(([0.], rec, [1.]))
        mpre = np.concatenate(([0.], prec, [0.]))

        # compute the precision envelope
        for i in range(mpre.size - 1, 0, -1):
            mpre[i - 1] = np.maximum(mpre[i - 1], mpre[i])

        # to calculate area under PR curve, look for points
        # where X axis (recall) changes value
        i = np.where(mrec[1:] != mrec[:-1])[0]

        # and sum (\Delta recall) * prec
        ap = np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1])
    return ap


def voc_eval(recs, imagenames, dets, classname, ovthresh=0.5, use_07_metric=False):
    """voc_eval's body from py-faster-rcnn; `recs[image]` is the parsed annotation (list of
    {'name', 'bbox', 'difficult'}), `dets` the lines of the detection file as
    (image_id, confidence, x1, y1, x2, y2)."""
    # extract gt objects for this class
    class_recs = {}
    npos = 0
    for imagename in imagenames:
        R = [obj for obj in recs[imagename] if obj['name'] == classname]
        bbox = np.array([x['bbox'] for x in R])
        difficult = np.array([x['difficult'] for x in R]).astype(bool)
        det = [False] * len(R)
        npos = npos + sum(~difficult)
        class_recs[imagename] = {'bbox': bbox, 'difficult': difficult, 'det': det}

    # read dets
    splitlines = dets
    image_ids = [x[0] for x in splitlines]
    confidence = np.array([float(x[1]) for x in splitlines])
    BB = np.array([[float(z) for z in x[2:]] for x in splitlines])

    nd = len(image_ids)
    tp = np.zeros(nd)
    fp = np.zeros(nd)
    if nd > 0:
        # sort by confidence
        sorted_ind = np.argsort(-confidence)
        BB = BB[sorted_ind, :]
        image_ids = [image_ids[x] for x in sorted_ind]

    # go down dets and mark TPs and FPs
    for d in range(nd):
        R = class_recs[image_ids[d]]
        bb = BB[d, :].astype(float)
        ovmax = -np.inf
        BBGT = R['bbox'].astype(float)

        if BBGT.size > 0:
            # compute overlaps
            # intersection
            ixmin = np.maximum(BBGT[:, 0], bb[0])
            iymin = np.maximum(BBGT[:, 1], bb[1])
            ixmax = np.minimum(BBGT[:, 2], bb[2])
            iymax = np.minimum(BBGT[:, 3], bb[3])
            iw = np.maximum(ixmax - ixmin + 1., 0.)
            ih = np.maximum(iymax - iymin + 1., 0.)
            inters = iw * ih

            # union
            uni = ((bb[2] - bb[0] + 1.) * (bb[3] - bb[1] + 1.) +
                   (BBGT[:, 2] - BBGT[:, 0] + 1.) *
                   (BBGT[:, 3] - BBGT[:, 1] + 1.) - inters)

            overlaps = inters / uni
            ovmax = np.max(overlaps)
            jmax = np.argmax(overlaps)

        if ovmax > ovthresh:
            if not R['difficult'][jmax]:
                if not R['det'][jmax]:
                    tp[d] = 1.
                    R['det'][jmax] = 1
                else:
                    fp[d] = 1.
        else:
            fp[d] = 1.

    # compute precision recall
    fp = np.cumsum(fp)
    tp = np.cumsum(tp)
    if npos == 0:
        return None  # voc_eval would divide by zero: no AP for the class
    rec = tp / float(npos)
    # avoid divide by zero in case the first detection matches a difficult
    # ground truth
    prec = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    ap = voc_ap(rec, prec, use_07_metric)
    return float(ap)


def coco_ap(data):
    import contextlib
    import io

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    frames = sorted({g['frame'] for g in data['gts']} | {d['frame'] for d in data['dets']})
    k = data['num_classes']
    gt = COCO()
    gt.dataset = {
        'images': [{'id': f + 1} for f in frames],
        'categories': [{'id': c + 1} for c in range(k)],
        'annotations': [
            {'id': n + 1, 'image_id': g['frame'] + 1, 'category_id': g['class'] + 1, 'bbox': g['coco'],
             'area': g['coco'][2] * g['coco'][3], 'iscrowd': 0}
            for n, g in enumerate(data['gts'])
        ],
    }
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes([
            {'image_id': d['frame'] + 1, 'category_id': d['class'] + 1, 'bbox': d['coco'], 'score': d['score']}
            for d in data['dets']
        ])
        E = COCOeval(gt, dt, 'bbox')
        E.params.iouThrs = np.array([0.5])
        E.params.maxDets = [1000000]
        E.params.areaRng = [[0.0, 1e10]]
        E.params.areaRngLbl = ['all']
        E.evaluate()
        E.accumulate()
    precision = E.eval['precision']  # [T, R, K, A, M]
    out = []
    for c in range(k):
        p = precision[0, :, c, 0, 0]
        out.append(None if (p < 0).any() else float(np.mean(p)))
    return out


def main():
    data = json.load(open(sys.argv[1]))
    k = data['num_classes']
    frames = sorted({g['frame'] for g in data['gts']} | {d['frame'] for d in data['dets']})
    recs = {f: [] for f in frames}
    for g in data['gts']:
        recs[g['frame']].append({'name': g['class'], 'bbox': g['voc'], 'difficult': int(g['difficult'])})
    out = {'voc07': [], 'voc10': []}
    for c in range(k):
        dets = [(d['frame'], d['score'], *d['voc']) for d in data['dets'] if d['class'] == c]
        out['voc07'].append(voc_eval(recs, frames, dets, c, 0.5, True))
        out['voc10'].append(voc_eval(recs, frames, dets, c, 0.5, False))
    if data.get('coco'):
        out['coco'] = coco_ap(data)
    json.dump(out, open(sys.argv[2], 'w'))


if __name__ == '__main__':
    main()
