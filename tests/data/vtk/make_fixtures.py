#!/usr/bin/python3
"""Writes the VTK fixtures of tests/unit/test_vtk.cpp with real VTK (python3-vtk9).

Run with Debian's /usr/bin/python3 (it has vtk and numpy):  /usr/bin/python3 make_fixtures.py
Re-runnable: it rewrites tests/data/vtk/* and the derived must-reject files in
tests/data/reject/vtk/ (their EXPECTED list is written here too).

Every file holds the same analytic fields on a 5x4x3 grid (i, j, k the sample indices):
  s  Float32 scalar   i + 10 j + 100 k
  v  Float64 vector   (i, 2 j, 3 k)
  t  Int16 scalar     i - j k           (negative values: checks signed conversion)
  c  a CellData array (tvz ignores cell arrays; its presence checks that)
.vti/STRUCTURED_POINTS: origin (0.5, -1, 2), spacing (0.25, 0.5, 2).
.vtr/RECTILINEAR_GRID: stretched coordinates X, Y, Z below.
series.pvd: three .vti steps listed out of time order; step value s + 1000 * (rank in time).
field_metadata_*.vtk, attribute_metadata_*.vtk: legacy files whose arrays carry METADATA blocks
(component names, information keys of several types), as VTK 9's vtkDataSetWriter writes them.
"""
import os
import re
import zlib

import numpy as np
import vtk
from vtk.util import numpy_support as ns

HERE = os.path.dirname(os.path.abspath(__file__))
REJECT = os.path.normpath(os.path.join(HERE, "..", "reject", "vtk"))
NX, NY, NZ = 5, 4, 3
ORIGIN = (0.5, -1.0, 2.0)
SPACING = (0.25, 0.5, 2.0)
X = [0.0, 0.1, 0.3, 0.7, 1.5]
Y = [-1.0, 0.0, 2.0, 5.0]
Z = [10.0, 11.0, 13.0]


def fields(offset=0.0):
    k, j, i = np.meshgrid(np.arange(NZ), np.arange(NY), np.arange(NX), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()  # x fastest, as VTK stores points
    s = ns.numpy_to_vtk((i + 10 * j + 100 * k + offset).astype(np.float32), deep=1)
    s.SetName("s")
    v = ns.numpy_to_vtk(np.stack([i, 2 * j, 3 * k], axis=1).astype(np.float64), deep=1)
    v.SetName("v")
    t = ns.numpy_to_vtk((i - j * k).astype(np.int16), deep=1)
    t.SetName("t")
    c = ns.numpy_to_vtk(np.arange((NX - 1) * (NY - 1) * (NZ - 1), dtype=np.float32), deep=1)
    c.SetName("c")
    return s, v, t, c


def fill(ds, offset=0.0, legacy=False):
    s, v, t, c = fields(offset)
    pd = ds.GetPointData()
    if legacy:  # active attributes become SCALARS / VECTORS, the rest a FIELD block
        pd.SetScalars(s)
        pd.SetVectors(v)
    else:
        pd.AddArray(s)
        pd.AddArray(v)
    pd.AddArray(t)
    ds.GetCellData().AddArray(c)
    return ds


def image(offset=0.0, legacy=False):
    img = vtk.vtkStructuredPoints() if legacy else vtk.vtkImageData()
    img.SetDimensions(NX, NY, NZ)
    img.SetOrigin(*ORIGIN)
    img.SetSpacing(*SPACING)
    return fill(img, offset, legacy)


def rect(coords=(X, Y, Z), legacy=False):
    g = vtk.vtkRectilinearGrid()
    g.SetDimensions(NX, NY, NZ)
    arrays = [ns.numpy_to_vtk(np.array(c, dtype=np.float64), deep=1) for c in coords]
    for a, name in zip(arrays, "xyz"):
        a.SetName(name)  # otherwise VTK names them after their address: files would differ per run
    g.SetXCoordinates(arrays[0])
    g.SetYCoordinates(arrays[1])
    g.SetZCoordinates(arrays[2])
    return fill(g, 0.0, legacy)


# Keys of this generator's own: an integer key and a string-vector key, whose serialised forms
# ("DATA 2", and "DATA 3" followed by three strings, one empty) a reader must tell apart.
LEVEL = vtk.vtkInformationIntegerKey.MakeKey("TVZ_LEVEL", "tvzFixture")
TAGS = vtk.vtkInformationStringVectorKey.MakeKey("TVZ_TAGS", "tvzFixture")


def with_metadata(ds):
    """Gives the arrays of `ds` component names and information keys, so that the legacy writer
    follows each with a METADATA block."""
    pd = ds.GetPointData()
    s, v, t = pd.GetArray("s"), pd.GetArray("v"), pd.GetArray("t")
    s.GetInformation().Set(vtk.vtkDataArray.UNITS_LABEL(), "K")
    v.SetComponentName(0, "vx")
    v.SetComponentName(2, "v z")  # component 1 stays unnamed: an empty line inside the block
    v.GetInformation().Set(LEVEL, 2)
    for tag in ("first", "", "two words"):
        v.GetInformation().Append(TAGS, tag)
    t.GetInformation().Set(vtk.vtkDataArray.COMPONENT_RANGE(), (-6.0, 4.0), 2)
    t.GetInformation().Set(LEVEL, 1)
    ds.GetCellData().GetArray("c").GetInformation().Set(vtk.vtkDataArray.UNITS_LABEL(), "cell%units")
    if isinstance(ds, vtk.vtkRectilinearGrid):
        ds.GetXCoordinates().GetInformation().Set(vtk.vtkDataArray.UNITS_LABEL(), "m")
    return ds


def check_metadata(path, blocks):
    """The fixture is only worth having if VTK wrote the blocks: count them, and read the file
    back with VTK's own reader to see the names and keys survive."""
    data = open(path, "rb").read()
    if data.count(b"\nMETADATA\n") != blocks or b"COMPONENT_NAMES\nvx\n\nv%20z\n" not in data:
        raise SystemExit("%s: expected %d METADATA blocks with v's component names" % (path, blocks))
    r = vtk.vtkDataSetReader()
    r.SetFileName(path)
    r.Update()
    v = r.GetOutput().GetPointData().GetArray("v")
    if v.GetComponentName(2) != "v z" or v.GetInformation().Length(TAGS) != 3 or v.GetInformation().Get(LEVEL) != 2:
        raise SystemExit("%s: VTK did not read back v's metadata" % path)


def write_xml(writer, data, path, mode, compress=False, header64=False, big=False, encode=False):
    writer.SetInputData(data)
    writer.SetFileName(path)
    {"ascii": writer.SetDataModeToAscii, "binary": writer.SetDataModeToBinary,
     "appended": writer.SetDataModeToAppended}[mode]()
    writer.SetEncodeAppendedData(1 if encode else 0)
    if compress:
        writer.SetCompressorTypeToZLib()
        writer.SetBlockSize(64)  # several blocks per array, so block bookkeeping is exercised
    else:
        writer.SetCompressorTypeToNone()
    if header64:
        writer.SetHeaderTypeToUInt64()
    else:
        writer.SetHeaderTypeToUInt32()
    if big:
        writer.SetByteOrderToBigEndian()
    else:
        writer.SetByteOrderToLittleEndian()
    if not writer.Write():
        raise SystemExit("VTK failed to write " + path)


def out(name):
    return os.path.join(HERE, name)


def rej(name):
    return os.path.join(REJECT, name)


def main():
    os.makedirs(REJECT, exist_ok=True)
    vti = vtk.vtkXMLImageDataWriter
    vtr = vtk.vtkXMLRectilinearGridWriter
    write_xml(vti(), image(), out("image_ascii.vti"), "ascii")
    write_xml(vti(), image(), out("image_binary.vti"), "binary")
    write_xml(vti(), image(), out("image_binary_zlib_u64.vti"), "binary", compress=True, header64=True)
    write_xml(vti(), image(), out("image_binary_be.vti"), "binary", big=True)
    write_xml(vti(), image(), out("image_appended_raw.vti"), "appended")
    write_xml(vti(), image(), out("image_appended_raw_zlib_u64.vti"), "appended", compress=True, header64=True)
    write_xml(vti(), image(), out("image_appended_raw_zlib_be.vti"), "appended", compress=True, big=True, header64=True)
    write_xml(vti(), image(), out("image_appended_base64.vti"), "appended", header64=True, encode=True)
    write_xml(vti(), image(), out("image_appended_base64_zlib.vti"), "appended", compress=True, encode=True)
    write_xml(vtr(), rect(), out("rect_ascii.vtr"), "ascii")
    write_xml(vtr(), rect(), out("rect_binary_be.vtr"), "binary", big=True)
    write_xml(vtr(), rect(), out("rect_appended_raw_u64.vtr"), "appended", header64=True)
    write_xml(vtr(), rect(), out("rect_appended_raw_zlib.vtr"), "appended", compress=True)

    # A time series: files written in one order, listed in the .pvd out of time order.
    times = [0.5, 1.25, 2.0]
    entries = []
    for rank, t in enumerate(times):
        name = "series_%d.vti" % rank
        write_xml(vti(), image(offset=1000.0 * rank), out(name), "appended", compress=True)
        entries.append((t, name))
    listed = [entries[2], entries[0], entries[1]]
    with open(out("series.pvd"), "w") as f:
        f.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                "  <Collection>\n")
        for t, name in listed:
            f.write('    <DataSet timestep="%g" group="" part="0" file="%s"/>\n' % (t, name))
        f.write("  </Collection>\n</VTKFile>\n")

    for ascii_mode, suffix in ((True, "ascii"), (False, "binary")):
        w = vtk.vtkStructuredPointsWriter()
        w.SetInputData(image(legacy=True))
        w.SetFileName(out("points_%s.vtk" % suffix))
        w.SetFileTypeToASCII() if ascii_mode else w.SetFileTypeToBinary()
        w.Write()
        w = vtk.vtkRectilinearGridWriter()
        w.SetInputData(rect(legacy=True))
        w.SetFileName(out("rect_%s.vtk" % suffix))
        w.SetFileTypeToASCII() if ascii_mode else w.SetFileTypeToBinary()
        w.Write()
    # VTK 9's legacy writer (file version 5.1) puts a METADATA block after every array that has
    # component names or information keys, FIELD arrays included. field_metadata_*: every array
    # a FIELD array (s, v, t on the points, c on the cells); attribute_metadata_*: s and v the
    # SCALARS and VECTORS of a rectilinear grid, t a FIELD array, x coordinates with a key too.
    for ascii_mode, suffix in ((True, "ascii"), (False, "binary")):
        for data, name in ((with_metadata(image()), "field_metadata"),
                           (with_metadata(rect(legacy=True)), "attribute_metadata")):
            w = vtk.vtkDataSetWriter()
            w.SetInputData(data)
            w.SetFileName(out("%s_%s.vtk" % (name, suffix)))
            w.SetFileTypeToASCII() if ascii_mode else w.SetFileTypeToBinary()
            if not w.Write():
                raise SystemExit("VTK failed to write " + name)
            check_metadata(out("%s_%s.vtk" % (name, suffix)), 5 if name == "attribute_metadata" else 4)
    # Older files say ASPECT_RATIO instead of SPACING (VTK's reader accepts both); VTK no longer
    # writes it, so this one is derived from the VTK output by renaming the keyword.
    text = open(out("points_ascii.vtk")).read()
    with open(out("points_aspect_ratio.vtk"), "w") as f:
        f.write(text.replace("# vtk DataFile Version 5.1", "# vtk DataFile Version 2.0")
                    .replace("SPACING", "ASPECT_RATIO"))

    make_rejects()


def make_rejects():
    for f in os.listdir(REJECT):
        os.remove(os.path.join(REJECT, f))
    expected = []

    def put(name, data, code):
        mode = "wb" if isinstance(data, bytes) else "w"
        with open(rej(name), mode) as f:
            f.write(data)
        expected.append((name, code))

    def appended_start(data):  # index of the first data byte, after '_'
        return data.index(b"_", data.index(b'<AppendedData encoding="raw">')) + 1

    raw = open(out("image_appended_raw.vti"), "rb").read()
    put("truncated_appended.vti", raw[: appended_start(raw) + 120], "truncated")
    rawz = open(out("image_appended_raw_zlib_u64.vti"), "rb").read()
    put("truncated_appended_zlib.vti", rawz[: appended_start(rawz) + 60], "truncated")
    # Corrupt the first compressed block: flip bytes inside its deflate stream.
    data_start = appended_start(rawz)
    nblocks = int.from_bytes(rawz[data_start:data_start + 8], "little")
    first_block = data_start + 8 * (3 + nblocks)
    bad = bytearray(rawz)
    for i in range(2, 12):
        bad[first_block + i] ^= 0x5A
    put("corrupt_zlib.vti", bytes(bad), "corrupt")
    # A compression header whose block size is far larger than zlib could ever expand the
    # stored bytes to: must be refused before allocating.
    huge = bytearray(rawz)
    huge[data_start + 8:data_start + 16] = (1 << 40).to_bytes(8, "little")
    put("huge_blocksize.vti", bytes(huge), "corrupt")

    asc = open(out("image_ascii.vti")).read()
    put("lying_tuples.vti", asc.replace('Name="s"', 'Name="s" NumberOfTuples="61"', 1), "corrupt")
    put("lying_extent.vti", asc.replace('"0 4 0 3 0 2"', '"0 4 0 3 0 3"'), "truncated")
    put("negative_extent.vti", asc.replace('"0 4 0 3 0 2"', '"0 4 0 -3 0 2"'), "bad_dims")
    put("overflow_extent.vti", asc.replace('"0 4 0 3 0 2"', '"0 2000000000 0 2000000000 0 2000000000"'), "bad_dims")
    put("huge_extent_number.vti", asc.replace('"0 4 0 3 0 2"', '"0 4 0 3 0 99999999999999999999999"'), "bad_dims")
    put("ascii_not_a_number.vti", re.sub(r'(Name="s"[^>]*>\s*)0 ', r"\1zero ", asc, count=1), "syntax")
    put("unclosed_tag.vti", asc[: asc.index("</PointData>")], "truncated")
    put("mismatched_tag.vti", asc.replace("</PointData>", "</CellData>", 1), "syntax")
    put("direction_rotated.vti", asc.replace('Direction="1 0 0 0 1 0 0 0 1"', 'Direction="0 1 0 1 0 0 0 0 1"'),
        "unsupported")
    put("not_vtk.vti", "<?xml version=\"1.0\"?>\n<html><body>hello</body></html>\n", "bad_magic")

    b64 = open(out("image_binary.vti")).read()
    put("bad_base64.vti", re.sub(r'(Name="s"[^>]*>\s*)(\S)', r"\1*\2", b64, count=1), "syntax")

    rasc = open(out("rect_ascii.vtr")).read()
    # The x coordinates are the first DataArray of <Coordinates>: 0 0.1 0.3 0.7 1.5.
    coords_at = rasc.index("<Coordinates>")
    head, tail = rasc[:coords_at], rasc[coords_at:]
    put("nonmonotone_coords.vtr", head + tail.replace("0.3 0.7", "0.7 0.3", 1), "non_monotone")
    put("nan_coords.vtr", head + tail.replace("0.3 0.7", "nan 0.7", 1), "not_finite")
    put("short_coords.vtr", head + tail.replace("0.3 0.7 1.5", "0.3 0.7", 1), "truncated")

    with open(rej("missing_file.pvd"), "w") as f:
        f.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                '    <DataSet timestep="0" part="0" file="../../vtk/series_0.vti"/>\n'
                '    <DataSet timestep="1" part="0" file="no_such_step.vti"/>\n  </Collection>\n</VTKFile>\n')
    expected.append(("missing_file.pvd", "io"))
    with open(rej("mismatched_grids.pvd"), "w") as f:
        f.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                '    <DataSet timestep="0" part="0" file="../../vtk/image_ascii.vti"/>\n'
                '    <DataSet timestep="1" part="0" file="../../vtk/rect_ascii.vtr"/>\n  </Collection>\n</VTKFile>\n')
    expected.append(("mismatched_grids.pvd", "corrupt"))
    with open(rej("duplicate_time.pvd"), "w") as f:
        f.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                '    <DataSet timestep="1" part="0" file="../../vtk/series_0.vti"/>\n'
                '    <DataSet timestep="1" part="0" file="../../vtk/series_1.vti"/>\n  </Collection>\n</VTKFile>\n')
    expected.append(("duplicate_time.pvd", "non_monotone"))

    lasc = open(out("rect_ascii.vtk")).read()
    xat = lasc.index("X_COORDINATES")
    put("legacy_nonmonotone_coords.vtk", lasc[:xat] + lasc[xat:].replace("0.3 0.7", "0.7 0.3", 1), "non_monotone")
    put("legacy_nan_coords.vtk", lasc[:xat] + lasc[xat:].replace("0.3 0.7", "nan 0.7", 1), "not_finite")
    pasc = open(out("points_ascii.vtk")).read()
    put("legacy_bad_header.vtk", pasc.replace("# vtk DataFile", "# vtk DataFiel", 1), "bad_magic")
    put("legacy_negative_dims.vtk", pasc.replace("DIMENSIONS 5 4 3", "DIMENSIONS 5 -4 3"), "bad_dims")
    put("legacy_overflow_dims.vtk", pasc.replace("DIMENSIONS 5 4 3", "DIMENSIONS 5000000 4000000 3000000"), "bad_dims")
    put("legacy_point_count.vtk", pasc.replace("POINT_DATA 60", "POINT_DATA 61"), "corrupt")
    put("legacy_ascii_short.vtk", pasc[: pasc.index("VECTORS")] + "VECTORS v double\n0 1 2\n", "truncated")
    pbin = open(out("points_binary.vtk"), "rb").read()
    put("legacy_binary_truncated.vtk", pbin[: pbin.index(b"VECTORS") + 40], "truncated")
    put("legacy_unknown_type.vtk", pasc.replace("SCALARS s float", "SCALARS s quaternion"), "bad_dtype")
    # METADATA blocks cut short or garbled (VTK 9 legacy files).
    fasc = open(out("field_metadata_ascii.vtk")).read()
    names = fasc.index("COMPONENT_NAMES\nvx\n")
    put("legacy_metadata_cut_in_names.vtk", fasc[: names + len("COMPONENT_NAMES\nvx\n")], "truncated")
    put("legacy_metadata_bad_key.vtk", fasc.replace("NAME UNITS_LABEL LOCATION vtkDataArray\nDATA K",
                                                    "UNITS_LABEL K", 1), "syntax")
    put("legacy_metadata_bad_count.vtk", fasc.replace("INFORMATION 2", "INFORMATION two", 1), "syntax")
    # Without the empty line closing s's block, t's array line would be read as a metadata line.
    s_block = fasc.index("DATA K\n\n")
    put("legacy_metadata_unclosed.vtk", fasc[:s_block] + "DATA K\n" + fasc[s_block + len("DATA K\n\n"):], "syntax")
    fbin = open(out("field_metadata_binary.vtk"), "rb").read()
    tags = fbin.index(b"NAME TVZ_TAGS")
    put("legacy_metadata_binary_cut_in_keys.vtk", fbin[: tags + len(b"NAME TVZ_TAGS LOCATION tvzFixture\nDATA 3\nfirst\n")],
        "truncated")

    with open(rej("EXPECTED"), "w") as f:
        for name, code in sorted(expected):
            f.write("%s %s\n" % (name, code))


if __name__ == "__main__":
    main()
