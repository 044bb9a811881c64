"""package.xml: well-formed XML, ROS package format 3, and the same package as setup.py."""

from pathlib import Path
import re
from xml.dom import minidom

from catkin_pkg.package import InvalidPackage, parse_package, parse_package_string
import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SCHEMA = 'http://download.ros.org/schema/package_format3.xsd'


@pytest.mark.linter
def test_xmllint():
    """
    The manifest is checked as ROS tools read it (catkin_pkg, which colcon and rosdep use).

    ament_xmllint would fetch the schema named in the manifest, and neither this machine nor CI
    can reach it, nor does a package ship it: catkin_pkg applies the format's rules instead
    (required and known tags, attributes, names, versions, maintainers, licenses).
    """
    path = PACKAGE_ROOT / 'package.xml'
    model = [n for n in minidom.parse(str(path)).childNodes
             if n.nodeType == n.PROCESSING_INSTRUCTION_NODE and n.target == 'xml-model']
    assert len(model) == 1 and f'href="{SCHEMA}"' in model[0].data
    warnings = []
    package = parse_package(str(path), warnings=warnings)
    package.validate(warnings=warnings)
    assert warnings == []
    assert package.package_format == 3
    setup = (PACKAGE_ROOT / 'setup.py').read_text()
    assert f"package_name = '{package.name}'" in setup
    assert re.search(rf"version='{re.escape(package.version)}'", setup)
    assert package.get_build_type() == 'ament_python'


@pytest.mark.linter
@pytest.mark.parametrize('change, what', [
    ('<maintainer email="rmlgs@example.com">RMLGS maintainers</maintainer>', 'maintainer'),
    ('<version>0.1.0</version>', 'version'), ('</package>', 'XML')])
def test_xmllint_catches_a_broken_manifest(change, what):
    """The check can fail: no maintainer, no version, or a manifest that is not XML."""
    text = (PACKAGE_ROOT / 'package.xml').read_text()
    assert change in text
    with pytest.raises(InvalidPackage, match=what):
        package = parse_package_string(text.replace(change, ''))
        package.validate()


@pytest.mark.linter
def test_xmllint_refuses_an_unknown_tag():
    """A tag the format does not have is an error."""
    text = (PACKAGE_ROOT / 'package.xml').read_text()
    text = text.replace('</license>', '</license>\n  <licence>x</licence>')
    with pytest.raises(InvalidPackage, match='licence'):
        parse_package_string(text)
