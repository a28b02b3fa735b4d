"""Mitsuba scene files for the photograph tests: a sphere under one point light."""


def point_light_xml(res=(32, 32), position=(3.0, 3.0, 3.0), wall=False) -> str:
    """A sphere (id "ball") under one point light (id "lamp"), the built-in scenes' camera;
    `wall` adds a diffuse wall behind it."""
    extra = ""
    if wall:
        extra = ('<shape type="rectangle" id="wall"><transform name="to_world"><scale value="5"/>'
                 '<translate value="0,0,-2"/></transform><bsdf type="diffuse"/></shape>')  # fmt: skip
    x, y, z = position
    return f"""<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="30"/>
    <transform name="to_world"><lookat origin="0,0,4.2" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{res[0]}"/>
      <integer name="height" value="{res[1]}"/><rfilter type="box"/></film>
  </sensor>
  <shape type="sphere" id="ball"><bsdf type="diffuse"/></shape>{extra}
  <emitter type="point" id="lamp"><point name="position" x="{x}" y="{y}" z="{z}"/>
    <rgb name="intensity" value="20"/></emitter>
</scene>"""
